"""``meshmark attack``: the registry's attacks on a file, into a new file that reads back."""

import meshmark_jax as mm
from meshmark_jax.attacks import REGISTRY
from meshmark_jax.cli import main


def test_attack_writes_the_attacked_mesh_and_keeps_the_input(tmp_path, spot_path, capsys):
    before = spot_path.read_bytes()
    out = tmp_path / "attacked.ply"
    assert main(["attack", str(spot_path), str(out), "quadric:0.5,noise:0.1", "--seed", "3"]) == 0
    attacked = mm.load_mesh(out)
    spot = mm.load_mesh(spot_path)
    assert abs(attacked.n_faces - spot.n_faces / 2) <= 0.02 * spot.n_faces
    assert "quadric:0.5, noise:0.1" in capsys.readouterr().out
    assert spot_path.read_bytes() == before
    # an existing output is kept unless --force
    assert main(["attack", str(spot_path), str(out), "quadric:0.5"]) == 2
    assert "exists" in capsys.readouterr().err
    assert mm.load_mesh(out).n_vertices == attacked.n_vertices


def test_attack_refuses_bad_requests_with_the_reason(tmp_path, spot_path, capsys):
    out = tmp_path / "a.obj"
    for bad, says in (
        ("warp:1", "unknown attack 'warp'"),
        ("quadric:2", "lie in (0, 1)"),
        ("quadric:x", "NAME:LEVEL"),
    ):
        assert main(["attack", str(spot_path), str(out), bad]) == 2
        assert says in capsys.readouterr().err and not out.exists()
    assert main(["attack", str(spot_path), str(spot_path), "loop"]) == 2
    assert "new file" in capsys.readouterr().err


def test_attack_list_names_every_registry_attack(capsys):
    assert main(["attack", "--list"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == list(REGISTRY)
