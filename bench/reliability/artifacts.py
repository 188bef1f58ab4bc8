"""Artifact faults: copies of a good artifact, each broken in one way."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

from metafollower.artifact import sha256_bytes

WEIGHTS = "weights.safetensors"
MANIFEST = "manifest.json"


def _weights(path: Path, change: Callable[[bytes], bytes], *, resum: bool) -> None:
    w = path / WEIGHTS
    data = change(w.read_bytes())
    w.write_bytes(data)
    if resum:  # the manifest vouches for the broken bytes: only parsing can tell
        _manifest(path, lambda m: {**m, "weights_sha256": sha256_bytes(data)})


def _manifest(path: Path, change: Callable[[dict], dict]) -> None:
    m = path / MANIFEST
    m.write_text(json.dumps(change(json.loads(m.read_text()))))


def _replace(path: Path, files: dict[str, str], *, clear: bool = False) -> None:
    if clear:
        for f in path.iterdir():
            f.unlink()
    for name, text in files.items():
        (path / name).write_text(text)


def _flip(data: bytes) -> bytes:
    b = bytearray(data)
    b[len(b) // 2] ^= 0x01
    return bytes(b)


FAULTS: dict[str, Callable[[Path], None]] = {
    "truncated weights": lambda p: _weights(p, lambda d: d[: len(d) // 2], resum=False),
    "one bit flipped": lambda p: _weights(p, _flip, resum=False),
    "truncated, checksum matching": lambda p: _weights(p, lambda d: d[: len(d) // 2], resum=True),
    "not safetensors, checksum matching": lambda p: _weights(p, lambda d: b"\0" * 64, resum=True),
    "wrong format version": lambda p: _manifest(p, lambda m: {**m, "format_version": 999}),
    "wrong checksum": lambda p: _manifest(p, lambda m: {**m, "weights_sha256": "0" * 64}),
    "manifest not JSON": lambda p: _replace(p, {MANIFEST: "{not json"}),
    "not an artifact": lambda p: _replace(p, {"README.txt": "some other directory"}, clear=True),
}


def broken_copy(good: Path, fault: str, dest: Path) -> Path:
    shutil.copytree(good, dest)
    FAULTS[fault](dest)
    return dest
