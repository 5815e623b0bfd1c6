"""Policy files: an ONNX model and its `PolicyMetadata`, loaded without running anything from the file.

An ONNX model is a protobuf message (graph, weights, strings): parsing it runs no code from it,
unlike a pickle or torch's ``.pt`` / ``.pt2`` archives (zips holding pickles). `load_policy`
checks, cheapest first, and refuses with one `InvalidPolicyError` line at the first failure:

1. a regular file of 1 byte to `MAX_POLICY_BYTES`, read once;
2. not a zip (torch archives), a pickle or text (named as such);
3. a protobuf ``onnx.load`` parses (``load_external_data=False``), with a graph, and no tensor whose
   data lives in another file (ONNX Runtime would read that path);
4. one `METADATA_KEY` entry, valid JSON `PolicyMetadata` matching the executor's
   (`oc_drake.policy.metadata.check_matches`);
5. one float input (batch, ``input_size``) and one float output (batch, ``output_size``), named as
   the metadata says, the batch axis free;
6. ONNX Runtime builds a CPU session (one intra-op and one inter-op thread) from the checked
   model's bytes, and a probe with a batch of 2 returns (2, ``output_size``).

No ``pickle``, ``torch.load`` or ``torch.export.load`` is ever called; this module does not import torch.
"""

from __future__ import annotations

import io
import os
import stat
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.errors import InvalidPolicyError
from oc_drake.policy.metadata import METADATA_KEY, PolicyMetadata, check_matches, executor_metadata

MAX_POLICY_BYTES = 256 * 2**20
"""Largest policy file read (256 MiB; the CF-Track actor is about 3 MB)."""

_TORCH_EXPORT = "a torch.export archive (.pt2): not loaded, loading one runs code from the file; export the actor to ONNX (oc_drake.policy.model.export_onnx)"
_TORCH_SAVE = "a torch.save archive (a pickle): not loaded, unpickling runs code from the file; export the actor to ONNX (oc_drake.policy.model.export_onnx)"
_PICKLE = "a pickle: not loaded, unpickling runs code from the file; a policy file is ONNX (oc_drake.policy.model.export_onnx)"


def _first_line(error: BaseException, limit: int = 160) -> str:
    lines = str(error).strip().splitlines()
    text = lines[0].strip() if lines else type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _read(path: Path) -> bytes:
    """The file's bytes, after checking it is a regular file of a policy's size."""
    where = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # a FIFO must not block the open
    except FileNotFoundError:
        raise InvalidPolicyError("no such file", path=where) from None
    except OSError as e:
        raise InvalidPolicyError(f"cannot open it ({e.strerror})", path=where) from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise InvalidPolicyError("a directory, not a policy file", path=where)
        if not stat.S_ISREG(info.st_mode):
            raise InvalidPolicyError("not a regular file", path=where)
        if info.st_size > MAX_POLICY_BYTES:
            raise InvalidPolicyError(
                f"too large: {info.st_size} bytes, a policy file is at most {MAX_POLICY_BYTES} bytes (256 MiB)", path=where
            )
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(MAX_POLICY_BYTES + 1)
    except OSError as e:
        raise InvalidPolicyError(f"cannot read it ({e.strerror})", path=where) from None
    finally:
        os.close(fd)
    if len(data) > MAX_POLICY_BYTES:
        raise InvalidPolicyError(f"too large: over {MAX_POLICY_BYTES} bytes (256 MiB) read", path=where)
    if not data:
        raise InvalidPolicyError("empty file (0 bytes), not an ONNX policy", path=where)
    return data


def _zip_kind(data: bytes) -> str:
    """What a zip file is, from its member names (the directory only: nothing is extracted)."""
    try:
        names = zipfile.ZipFile(io.BytesIO(data)).namelist()
    except Exception:  # noqa: BLE001 - any corrupt directory: still a zip by its magic
        names = []
    if any(n == "archive_format" or n.endswith("/archive_format") for n in names):
        return _TORCH_EXPORT
    if any(n == "data.pkl" or n.endswith("/data.pkl") for n in names):
        return _TORCH_SAVE
    return "a zip archive, not an ONNX model"


def _not_onnx(data: bytes) -> str | None:
    """Why ``data`` is recognisably something other than an ONNX model, or ``None``."""
    if data.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return _zip_kind(data)
    if len(data) >= 2 and data[0] == 0x80 and 2 <= data[1] <= 5:  # pickle protocols 2 to 5 start with PROTO n
        return _PICKLE
    head = data[:4096]
    if not any(b < 0x20 and b not in b"\t\n\r" or b == 0x7F for b in head):  # an ONNX model starts with 0x08
        return "a text file, not an ONNX model"
    return None


def _tensors(graph: Any) -> Iterator[Any]:
    """Every TensorProto of ``graph`` and of its subgraphs (initializers, sparse ones, node attributes)."""
    yield from graph.initializer
    for sparse in graph.sparse_initializer:
        yield sparse.values
        yield sparse.indices
    for node in graph.node:
        yield from _attribute_tensors(node.attribute)


def _attribute_tensors(attributes: Any) -> Iterator[Any]:
    for a in attributes:
        if a.HasField("t"):
            yield a.t
        yield from a.tensors
        if a.HasField("sparse_tensor"):
            yield a.sparse_tensor.values
            yield a.sparse_tensor.indices
        for sparse in a.sparse_tensors:
            yield sparse.values
            yield sparse.indices
        if a.HasField("g"):
            yield from _tensors(a.g)
        for g in a.graphs:
            yield from _tensors(g)


def _model_tensors(model: Any) -> Iterator[Any]:
    yield from _tensors(model.graph)
    for function in model.functions:
        for node in function.node:
            yield from _attribute_tensors(node.attribute)


def _shape(value_info: Any) -> tuple[int | str | None, ...]:
    """A graph port's shape: each dimension's size, its symbolic name, or ``None`` when unset."""
    dims: list[int | str | None] = []
    for d in value_info.type.tensor_type.shape.dim:
        dims.append(d.dim_value if d.HasField("dim_value") else d.dim_param if d.HasField("dim_param") else None)
    return tuple(dims)


def _check_port(role: str, ports: list[Any], name: str, size: int) -> None:
    """Exactly one float32 port called ``name`` of shape (free batch, ``size``)."""
    from onnx import TensorProto

    expected = f"one float32 {role} {name!r} of shape (batch, {size})"
    found = [f"{p.name!r} {_shape(p)}" for p in ports]
    if len(ports) != 1:
        raise InvalidPolicyError(f"expected {expected}, found {len(ports)}: {', '.join(found)[:120]}", field=role)
    (port,) = ports
    dims = _shape(port)
    batch_free = len(dims) == 2 and not isinstance(dims[0], int)
    if (
        port.name != name
        or not port.type.HasField("tensor_type")
        or port.type.tensor_type.elem_type != TensorProto.FLOAT
        or not batch_free
        or dims[1] != size
    ):
        kind = TensorProto.DataType.Name(port.type.tensor_type.elem_type) if port.type.HasField("tensor_type") else "non-tensor"
        raise InvalidPolicyError(f"expected {expected}, found {port.name[:60]!r} {kind.lower()} {dims}", field=role)


def _session(model_bytes: bytes) -> Any:
    """An ONNX Runtime CPU session of ``model_bytes``: one intra-op thread, one inter-op thread, sequential."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3  # errors come back as exceptions; no warnings on stderr
    options.add_session_config_entry("session.load_model_format", "ONNX")
    return ort.InferenceSession(model_bytes, sess_options=options, providers=["CPUExecutionProvider"])


class OnnxPolicy:
    """A policy file loaded for inference (`load_policy` builds one): float32 in, float64 out.

    Attributes:
        metadata: what the file says about itself (checked against the executor's).
        path: the file it came from.
    """

    def __init__(self, *, session: Any, metadata: PolicyMetadata, path: Path) -> None:
        self._session = session
        self.metadata = metadata
        self.path = path

    def __call__(self, obs: ArrayLike) -> NDArray[np.float64]:
        """(input_size,) or (N, input_size) observations -> (output_size,) or (N, output_size) actions, float64.

        Raises:
            ValueError: ``obs`` is neither shape.
        """
        x = np.asarray(obs, dtype=np.float32)
        n = self.metadata.input_size
        if x.ndim not in (1, 2) or x.shape[-1] != n:
            raise ValueError(f"obs: expected shape ({n},) or (N, {n}), found {x.shape}")
        batch = np.ascontiguousarray(x.reshape(-1, n))
        (y,) = self._session.run([self.metadata.output_name], {self.metadata.input_name: batch})
        actions = np.asarray(y, dtype=np.float64)
        return actions[0] if x.ndim == 1 else actions


def load_policy(path: Path | str, *, expected: PolicyMetadata | None = None) -> OnnxPolicy:
    """Load a policy file (ONNX with `PolicyMetadata`) after the checks of this module's docstring.

    Args:
        path: the ``.onnx`` file (`oc_drake.policy.model.export_onnx`).
        expected: the metadata the caller runs (default `executor_metadata`, the Drake policy executor's).

    Raises:
        InvalidPolicyError: the file is not a policy, or not one ``expected`` describes; one line naming
            the file, the field and the expected and found values.
    """
    path = Path(path)
    where = str(path)
    data = _read(path)
    other = _not_onnx(data)
    if other is not None:
        raise InvalidPolicyError(other, path=where)
    import onnx

    try:
        model = onnx.load(io.BytesIO(data), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - protobuf's DecodeError or whatever a corrupt message raises
        raise InvalidPolicyError(f"not an ONNX model ({_first_line(e)})", path=where) from None
    if not model.HasField("graph") or len(model.graph.node) == 0:
        raise InvalidPolicyError("not an ONNX model (no graph)", path=where)
    for tensor in _model_tensors(model):
        if tensor.data_location == onnx.TensorProto.EXTERNAL or len(tensor.external_data) > 0:
            raise InvalidPolicyError(
                f"tensor {tensor.name[:60]!r} keeps its data in another file; a policy file must hold all its weights",
                path=where,
            )
    entries = [p.value for p in model.metadata_props if p.key == METADATA_KEY]
    if not entries:
        raise InvalidPolicyError(f"no {METADATA_KEY!r} metadata: not a policy written by export_onnx", path=where)
    if len(entries) > 1:
        raise InvalidPolicyError(f"{len(entries)} {METADATA_KEY!r} entries, expected 1", field="metadata", path=where)
    try:
        metadata = PolicyMetadata.from_json(entries[0])
        check_matches(metadata, expected if expected is not None else executor_metadata())
        initializers = {t.name for t in model.graph.initializer}
        inputs = [p for p in model.graph.input if p.name not in initializers]
        _check_port("input", inputs, metadata.input_name, metadata.input_size)
        _check_port("output", list(model.graph.output), metadata.output_name, metadata.output_size)
    except InvalidPolicyError as e:
        raise InvalidPolicyError(e.reason, field=e.field, path=where) from None
    try:
        session = _session(model.SerializeToString())
        probe = session.run([metadata.output_name], {metadata.input_name: np.zeros((2, metadata.input_size), np.float32)})[0]
    except Exception as e:  # noqa: BLE001 - ONNX Runtime's errors share no base class but Exception
        raise InvalidPolicyError(f"ONNX Runtime cannot run it ({_first_line(e)})", path=where) from None
    if np.shape(probe) != (2, metadata.output_size):
        raise InvalidPolicyError(
            f"expected shape (2, {metadata.output_size}) for a batch of 2, found {np.shape(probe)}", field="output", path=where
        )
    return OnnxPolicy(session=session, metadata=metadata, path=path)
