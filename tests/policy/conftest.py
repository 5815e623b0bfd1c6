"""Policy files for the tests: one exported actor per session."""

from __future__ import annotations

import pytest

from oc_drake.policy.metadata import executor_metadata


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """(actor, path): a seeded `TransformerActor` and its policy file."""
    import torch

    from oc_drake.policy.model import TransformerActor, export_onnx

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(3)
        actor = TransformerActor()
    path = export_onnx(actor, tmp_path_factory.mktemp("exported") / "actor.onnx", executor_metadata())
    return actor, path
