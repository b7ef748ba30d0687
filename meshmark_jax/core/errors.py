"""Exceptions raised at the boundary of the library.

Every error a user can cause (a bad file, bad array, degenerate geometry, a bad key) is a
``MeshmarkError``; all of them are also ``ValueError`` so generic handlers keep working.
"""

from __future__ import annotations

__all__ = [
    "MeshFormatError",
    "MeshGeometryError",
    "MeshmarkError",
    "MissingExtraError",
    "NotAMeshError",
    "OutputExistsError",
    "SecretError",
    "WriteVerificationError",
]


class MeshmarkError(ValueError):
    """Base class of the errors that a user's input can cause."""


class MeshFormatError(MeshmarkError):
    """A file could not be read or written as a mesh (missing, empty, garbled, unsupported)."""


class MeshGeometryError(MeshmarkError):
    """A mesh has unusable geometry: NaN/Inf, no faces, too few vertices, all points equal."""


class NotAMeshError(MeshmarkError, TypeError):
    """Something other than a ``Mesh`` of arrays was given (a ``trimesh.Trimesh``, a list)."""


class SecretError(MeshmarkError):
    """A key or secret could not be used (empty passphrase, bad key file)."""


class OutputExistsError(MeshmarkError):
    """Refused to write: the output exists (use ``force``) or is the input itself."""


class MissingExtraError(MeshmarkError, ImportError):
    """An optional dependency is needed; the message names the extra to install."""


class WriteVerificationError(MeshFormatError):
    """A written file did not read back as the mesh that was written; nothing was kept."""


class MarkNotTakenError(MeshmarkError):
    """The embedding ran but the detector's self-check on the result does not find the mark.

    Attributes:
        detection: the self-check's ``Detection`` (z, p-value, usable intervals) on the
            would-be marked mesh.
    """

    def __init__(self, message: str, detection=None):
        super().__init__(message)
        self.detection = detection
