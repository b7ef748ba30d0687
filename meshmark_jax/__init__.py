"""meshmark-jax: blind robust watermarking of 3D meshes (Zafeiriou, Tefas, Pitas, ICIP 2005).

Pipeline: mesh -> canonical frame -> neighbourhood operator -> key schedule -> embed / detect.
"""

from .analysis import Analysis, analyse
from .detect import Detection, DetectionBatch, detect, detect_many
from .embed import embed
from .errors import (
    MarkNotTakenError,
    MeshFormatError,
    MeshGeometryError,
    MeshmarkError,
    MissingExtraError,
    OutputExistsError,
    SecretError,
)
from .experiment import ExperimentResult, run_experiment
from .frame import Frame, canonical_frame
from .io import bundled_mesh_path, load_mesh, save_mesh
from .keys import Key, Schedule, schedule
from .mesh import Mesh, make_mesh
from .params import Params
from .soft import SoftDetection, soft_ratio

__version__ = "0.1.0"

__all__ = [
    "Analysis", "Detection", "DetectionBatch", "ExperimentResult", "Frame", "Key", "Mesh",
    "MarkNotTakenError", "MeshFormatError",
    "MeshGeometryError", "MeshmarkError", "MissingExtraError", "OutputExistsError", "Params",
    "Schedule", "SecretError", "analyse", "bundled_mesh_path", "canonical_frame", "detect",
    "detect_many", "embed", "load_mesh", "make_mesh", "run_experiment", "save_mesh", "schedule",
    "SoftDetection", "soft_ratio",
]  # fmt: skip
