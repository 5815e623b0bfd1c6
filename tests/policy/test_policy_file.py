"""Policy files: export then load matches torch, every kind of bad file is refused in one line, loading runs no code."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from oc_drake.errors import InvalidPolicyError, OcDrakeError
from oc_drake.policy.metadata import METADATA_KEY, executor_metadata
from oc_drake.policy.onnx_policy import MAX_POLICY_BYTES, OnnxPolicy, load_policy
from tests.policy.onnx_files import linear_model

REPO = Path(__file__).resolve().parents[2]


def test_export_then_load_matches_the_torch_actor_batched_and_single(exported):
    import torch

    actor, path = exported
    obs = np.random.default_rng(0).normal(size=(100, 1229))
    with torch.inference_mode():
        expected = actor(torch.as_tensor(obs, dtype=torch.float32)).double().numpy()
    policy = load_policy(path)
    assert isinstance(policy, OnnxPolicy) and policy.metadata.joint_names == executor_metadata().joint_names
    batch = policy(obs)
    assert batch.shape == (100, 29) and batch.dtype == np.float64
    np.testing.assert_allclose(batch, expected, atol=1e-5)
    assert np.abs(expected).max() > 0.1  # random weights give actions well away from zero
    single = np.array([policy(o) for o in obs[:10]])  # one env: (1229,) in, (29,) out
    assert single.shape == (10, 29)
    np.testing.assert_allclose(single, expected[:10], atol=1e-5)
    with pytest.raises(ValueError, match=r"obs: expected shape \(1229,\) or \(N, 1229\), found \(3, 1228\)"):
        policy(obs[:3, :-1])


def test_the_loaded_graph_computes_what_it_holds():
    """An independent reference: a hand-built linear graph against numpy."""
    rng = np.random.default_rng(1)
    w = rng.normal(size=(1229, 29)).astype(np.float32)
    policy_path = Path(os.environ.get("TMPDIR", "/tmp")) / f"linear-{os.getpid()}.onnx"
    policy_path.write_bytes(linear_model(w, metadata=executor_metadata().to_json()).SerializeToString())
    try:
        obs = rng.normal(size=(7, 1229))
        np.testing.assert_allclose(load_policy(policy_path)(obs), obs.astype(np.float32) @ w, rtol=1e-4, atol=1e-4)
    finally:
        policy_path.unlink()


def test_the_file_is_onnx_with_the_metadata_and_a_free_batch_axis(exported):
    import onnx

    _, path = exported
    model = onnx.load(str(path), load_external_data=False)
    (entry,) = [p for p in model.metadata_props if p.key == METADATA_KEY]
    assert json.loads(entry.value)["joint_names"][0] == "left_hip_pitch_joint"
    (x,) = model.graph.input
    assert x.name == "observation" and x.type.tensor_type.shape.dim[0].dim_param != ""
    assert x.type.tensor_type.shape.dim[1].dim_value == 1229


def test_the_session_runs_on_one_thread(exported):
    policy = load_policy(exported[1])
    options = policy._session.get_session_options()
    assert options.intra_op_num_threads == 1 and options.inter_op_num_threads == 1
    assert policy._session.get_providers() == ["CPUExecutionProvider"]


def test_onnxruntime_time_per_call_on_one_observation(exported):
    import torch

    actor, path = exported
    policy = load_policy(path)
    obs = np.random.default_rng(2).normal(size=1229)
    for _ in range(20):
        policy(obs)
    times = []
    for _ in range(200):
        start = time.perf_counter()
        policy(obs)
        times.append(time.perf_counter() - start)
    torch.set_num_threads(1)
    x = torch.as_tensor(obs[None], dtype=torch.float32)
    eager = []
    with torch.inference_mode():
        for _ in range(50):
            start = time.perf_counter()
            actor(x)
            eager.append(time.perf_counter() - start)
    print(
        f"\nonnxruntime, one observation, one thread: median {np.median(times) * 1e3:.2f} ms, "
        f"p90 {np.percentile(times, 90) * 1e3:.2f} ms; torch eager: median {np.median(eager) * 1e3:.2f} ms"
    )


# ---- bad files -------------------------------------------------------------------------------


def _write(name: str, data: bytes):
    def make(tmp: Path) -> Path:
        path = tmp / name
        path.write_bytes(data)
        return path

    return make


def _onnx(name: str, model_fn):
    def make(tmp: Path) -> Path:
        path = tmp / name
        path.write_bytes(model_fn().SerializeToString())
        return path

    return make


def _meta(**changes) -> str:
    raw = json.loads(executor_metadata().to_json())
    raw.update(changes)
    return json.dumps(raw)


def _zip(name: str, members: dict[str, bytes]):
    def make(tmp: Path) -> Path:
        path = tmp / name
        with zipfile.ZipFile(path, "w") as z:
            for member, data in members.items():
                z.writestr(member, data)
        return path

    return make


def _torch_export_archive(tmp: Path) -> Path:
    import torch

    class Tiny(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.linear = torch.nn.Linear(3, 2)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.linear(x)

    path = tmp / "policy.pt2"
    torch.export.save(torch.export.export(Tiny(), (torch.zeros(1, 3),)), str(path))
    return path


def _torch_save_archive(tmp: Path) -> Path:
    import torch

    path = tmp / "actor.pt"
    torch.save({"weight": torch.zeros(3)}, path)
    return path


def _directory(tmp: Path) -> Path:
    (tmp / "policy.onnx").mkdir()
    return tmp / "policy.onnx"


def _fifo(tmp: Path) -> Path:
    os.mkfifo(tmp / "policy.onnx")
    return tmp / "policy.onnx"


def _too_large(tmp: Path) -> Path:
    path = tmp / "huge.onnx"
    with open(path, "wb") as f:
        f.truncate(MAX_POLICY_BYTES + 1)  # sparse: nothing written
    return path


def _external_data():
    from onnx import TensorProto

    model = linear_model(metadata=executor_metadata().to_json())
    weight = model.graph.initializer[0]
    weight.ClearField("raw_data")
    weight.data_location = TensorProto.EXTERNAL
    entry = weight.external_data.add()
    entry.key, entry.value = "location", "/etc/passwd"
    return model


def _unknown_op():

    model = linear_model(metadata=executor_metadata().to_json())
    model.graph.node[0].op_type = "NoSuchOp"
    return model


def _no_graph():
    from onnx import helper

    model = helper.make_model(helper.make_graph([], "empty", [], []), ir_version=10)
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, executor_metadata().to_json()
    return model


def _two_entries():
    model = linear_model(metadata=executor_metadata().to_json())
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, executor_metadata().to_json()
    return model


GOOD = executor_metadata().to_json()
LYING = np.zeros((1229, 28), np.float32)  # computes 28 actions while declaring 29

BAD_FILES = [
    # (id, how to make it, the field the error names (or None), a part of its message)
    ("missing", lambda tmp: tmp / "absent.onnx", None, "no such file"),
    ("directory", _directory, None, "a directory, not a policy file"),
    ("fifo", _fifo, None, "not a regular file"),
    ("empty", _write("empty.onnx", b""), None, "empty file (0 bytes)"),
    ("text", _write("policy.onnx", b"# my policy\nweights = [1, 2, 3]\n"), None, "a text file, not an ONNX model"),
    ("pickle", _write("policy.onnx", pickle.dumps({"weights": [1.0, 2.0]})), None, "a pickle: not loaded"),
    ("zip of something else", _zip("policy.onnx", {"readme.txt": b"hello"}), None, "a zip archive, not an ONNX model"),
    ("torch.export archive", _torch_export_archive, None, "a torch.export archive (.pt2): not loaded"),
    ("torch.save archive", _torch_save_archive, None, "a torch.save archive (a pickle): not loaded"),
    ("corrupt protobuf", _write("policy.onnx", b"\x08\x0a\x3a\xff\xff\xff\xff\x0f\x01"), None, "not an ONNX model ("),
    (
        "too large",
        _too_large,
        None,
        f"too large: {MAX_POLICY_BYTES + 1} bytes, a policy file is at most {MAX_POLICY_BYTES} bytes (256 MiB)",
    ),
    ("no graph", _onnx("policy.onnx", _no_graph), None, "not an ONNX model (no graph)"),
    ("no metadata", _onnx("policy.onnx", lambda: linear_model()), None, "no 'oc_drake.policy' metadata"),
    ("metadata not JSON", _onnx("policy.onnx", lambda: linear_model(metadata="kp=1")), "metadata", "not JSON"),
    ("two metadata entries", _onnx("policy.onnx", _two_entries), "metadata", "2 'oc_drake.policy' entries, expected 1"),
    (
        "wrong metadata",
        _onnx("policy.onnx", lambda: linear_model(metadata=_meta(control_period_s=0.01))),
        "metadata.control_period_s",
        "expected 0.02, found 0.01",
    ),
    (
        "future format",
        _onnx("policy.onnx", lambda: linear_model(metadata=_meta(format_version=2))),
        "metadata.format_version",
        "expected 1, found 2",
    ),
    (
        "input too short",
        _onnx("policy.onnx", lambda: linear_model(np.zeros((1228, 29), np.float32), metadata=GOOD, input_shape=("batch", 1228))),
        "input",
        "found 'observation' float ('batch', 1228)",
    ),
    (
        "fixed batch",
        _onnx("policy.onnx", lambda: linear_model(metadata=GOOD, input_shape=(1, 1229))),
        "input",
        "found 'observation' float (1, 1229)",
    ),
    ("input renamed", _onnx("policy.onnx", lambda: linear_model(metadata=GOOD, input_name="obs")), "input", "found 'obs' float"),
    (
        "output declared 28",
        _onnx("policy.onnx", lambda: linear_model(LYING, metadata=GOOD, output_shape=("batch", 28))),
        "output",
        "of shape (batch, 29), found 'action' float ('batch', 28)",
    ),
    (
        "output computes 28",
        _onnx("policy.onnx", lambda: linear_model(LYING, metadata=GOOD)),
        "output",
        "expected shape (2, 29) for a batch of 2, found (2, 28)",
    ),
    ("external data", _onnx("policy.onnx", _external_data), None, "keeps its data in another file"),
    ("unknown operator", _onnx("policy.onnx", _unknown_op), None, "ONNX Runtime cannot run it"),
]


@pytest.mark.parametrize(("make", "field", "message"), [b[1:] for b in BAD_FILES], ids=[b[0] for b in BAD_FILES])
def test_every_kind_of_bad_file_is_refused_with_one_typed_line(make, field, message, tmp_path):
    path = make(tmp_path)
    with pytest.raises(InvalidPolicyError) as info:
        load_policy(path)
    e = info.value
    text = str(e)
    assert isinstance(e, OcDrakeError) and e.path == str(path) and e.field == field, text
    assert text.startswith(repr(str(path)) + ": ") and message in text, text
    assert "\n" not in text and len(text) < 400, text


def test_the_too_large_bound_is_checked_before_reading(tmp_path, monkeypatch):
    path = _too_large(tmp_path)
    reads = []
    real_fdopen = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda *a, **k: reads.append(a) or real_fdopen(*a, **k))
    with pytest.raises(InvalidPolicyError, match="too large"):
        load_policy(path)
    assert reads == []
    load_policy(_onnx("ok.onnx", lambda: linear_model(metadata=GOOD))(tmp_path))
    assert len(reads) == 1  # the spy sees the read of a file within the bound


# ---- malicious files ---------------------------------------------------------------------------


class _WritesMarker:
    """Unpickling this runs ``exec``, which writes the marker file: what a crafted checkpoint does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (exec, (f"open({str(self.marker)!r}, 'w').write('code from the file ran')",))


def _payload(marker: Path, protocol: int = pickle.DEFAULT_PROTOCOL) -> bytes:
    return pickle.dumps(_WritesMarker(marker), protocol=protocol)


def _evil_torch_save(path: Path, marker: Path) -> Path:
    """A zip laid out like `torch.save`'s, its data.pkl the payload."""
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("archive/data.pkl", _payload(marker, protocol=2))  # torch.save's own protocol
        z.writestr("archive/byteorder", b"little")
        z.writestr("archive/version", b"3\n")
        z.writestr("archive/.data/version", b"3\n")
    return path


def _evil_torch_export(path: Path, marker: Path, tmp: Path) -> Path:
    """A real torch.export archive whose weights config says ``use_pickle`` for a weight that is the payload."""
    real = _torch_export_archive(tmp)
    with zipfile.ZipFile(real) as src, zipfile.ZipFile(path, "w") as out:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename.endswith("data/weights/model_weights_config.json"):
                config = json.loads(data)
                for entry in config["config"].values():
                    entry["use_pickle"] = True
                data = json.dumps(config).encode()
            elif "/data/weights/weight_" in info.filename:
                data = _payload(marker)
            out.writestr(info.filename, data)
    return path


def _evil_metadata(path: Path, marker: Path) -> Path:
    """An ONNX model whose metadata value is a pickle (protocol 0: ASCII, so it fits a string field)."""
    value = _payload(marker, protocol=0).decode("ascii")
    path.write_bytes(linear_model(metadata=value).SerializeToString())
    return path


def _malicious_files(tmp: Path, marker: Path) -> dict[str, Path]:
    files = {
        "pickle": tmp / "evil.pkl",
        "pickle named .onnx": tmp / "evil-pickle.onnx",
    }
    files["pickle"].write_bytes(_payload(marker))
    files["pickle named .onnx"].write_bytes(_payload(marker))
    files["torch.save zip"] = _evil_torch_save(tmp / "evil.pt", marker)
    files["torch.export zip"] = _evil_torch_export(tmp / "evil.pt2", marker, tmp)
    files["torch.export zip named .onnx"] = _evil_torch_export(tmp / "evil-pt2.onnx", marker, tmp)
    files["onnx with pickled metadata"] = _evil_metadata(tmp / "evil-metadata.onnx", marker)
    return files


def test_the_payloads_do_run_code_when_unpickled_or_torch_loaded(tmp_path):
    """The control: each malicious file runs its payload through the loader it was made for."""
    import torch

    for kind in ("pickle", "torch.save", "torch.export", "metadata"):
        marker = tmp_path / f"control-{kind}"
        (tmp_path / kind).mkdir()
        if kind == "pickle":
            pickle.loads(_payload(marker))
        elif kind == "torch.save":
            try:
                torch.load(_evil_torch_save(tmp_path / kind / "x.pt", marker), weights_only=False)
            except Exception:  # noqa: BLE001 - the payload returns None, which torch then chokes on
                pass
        elif kind == "torch.export":
            try:
                torch.export.load(str(_evil_torch_export(tmp_path / kind / "x.pt2", marker, tmp_path / kind)))
            except Exception:  # noqa: BLE001 - as above
                pass
        else:
            import onnx

            model = onnx.load(str(_evil_metadata(tmp_path / kind / "x.onnx", marker)))
            pickle.loads(model.metadata_props[0].value.encode("ascii"))
        assert marker.read_text() == "code from the file ran", kind


def test_malicious_files_are_refused_and_run_nothing(tmp_path, monkeypatch):
    import torch

    marker = tmp_path / "marker"
    files = _malicious_files(tmp_path, marker)
    calls: list[str] = []

    def forbid(name):  # type: ignore[no-untyped-def]
        def call(*args, **kwargs):  # type: ignore[no-untyped-def]
            calls.append(name)
            raise AssertionError(f"{name} was called")

        return call

    for module, name in ((pickle, "load"), (pickle, "loads"), (pickle, "Unpickler"), (torch, "load")):
        monkeypatch.setattr(module, name, forbid(f"{module.__name__}.{name}"))
    monkeypatch.setattr(torch.export, "load", forbid("torch.export.load"))
    for kind, path in files.items():
        with pytest.raises(InvalidPolicyError) as info:
            load_policy(path)
        assert "\n" not in str(info.value), kind
    assert calls == [] and not marker.exists()


def test_malicious_files_are_refused_by_the_command_line(tmp_path):
    marker = tmp_path / "marker"
    files = _malicious_files(tmp_path, marker)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for kind, path in files.items():
        r = subprocess.run(
            [sys.executable, "-m", "oc_drake.cli", "run", "--task", "carry-box", "--executor", "policy", "--seed", "0"]
            + ["--checkpoint", str(path), "--out", str(tmp_path / "out"), "--no-progress", "--duration", "1"],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert r.returncode == 2, (kind, r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: --checkpoint: {str(path)!r}: "), (kind, r.stderr)
        assert "Traceback" not in r.stderr and r.stdout == "", kind
        assert not marker.exists(), kind
    assert not (tmp_path / "out").exists()  # refused before anything was written


# ---- training checkpoints ---------------------------------------------------------------------


def test_a_training_checkpoint_round_trips_through_weights_only(tmp_path):
    import torch

    from oc_drake.policy.model import TransformerActor, load_training_checkpoint, save_training_checkpoint

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(5)
        actor = TransformerActor()
    path = save_training_checkpoint(actor, tmp_path / "actor.pt")
    loaded = load_training_checkpoint(path)
    x = torch.as_tensor(np.random.default_rng(3).normal(size=(4, 1229)), dtype=torch.float32)
    with torch.inference_mode():
        assert not torch.equal(TransformerActor()(x), actor(x))  # a fresh actor differs ...
        torch.testing.assert_close(loaded.eval()(x), actor.eval()(x), rtol=0, atol=0)  # ... the loaded one does not


def test_a_malicious_training_checkpoint_is_refused_by_weights_only(tmp_path):
    from oc_drake.policy.model import load_training_checkpoint

    marker = tmp_path / "marker"
    evil = _evil_torch_save(tmp_path / "evil.pt", marker)
    for path, reason in (
        (evil, "not a weights-only training checkpoint (Weights only load failed"),
        (tmp_path / "absent.pt", "no such file"),
    ):
        with pytest.raises(InvalidPolicyError) as info:
            load_training_checkpoint(path)
        assert info.value.reason.startswith(reason) and "\n" not in str(info.value), str(info.value)
    assert not marker.exists()


def test_the_loader_imports_no_torch_drake_or_mujoco():
    code = (
        "import sys, json\nimport oc_drake.policy.onnx_policy, oc_drake.policy.metadata\n"
        "print(json.dumps([m for m in ('torch', 'pydrake', 'mujoco') if m in sys.modules]))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)}
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []
