"""Option names: experiment --attacks, with the old --preset spelling warning."""

import pytest

from meshmark_jax.cli import build_parser
from meshmark_jax.cli.commands import _attack_set


def test_experiment_attacks_and_the_deprecated_preset():
    parser = build_parser()
    args = parser.parse_args(["experiment", "m.off", "--attacks", "benchmark"])
    assert _attack_set(args) == "benchmark"
    assert _attack_set(parser.parse_args(["experiment", "m.off"])) == "paper"
    old = parser.parse_args(["experiment", "m.off", "--preset", "benchmark"])
    with pytest.warns(FutureWarning, match="--attacks"):
        assert _attack_set(old) == "benchmark"
    # --preset in embed/detect names the scheme settings
    assert (
        parser.parse_args(["detect", "f.obj", "--key", "k", "--preset", "paper"]).preset == "paper"
    )
