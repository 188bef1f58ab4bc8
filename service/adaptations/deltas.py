"""Storage form of a driver's delta (safetensors bytes) and serving weights from it."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors

from metafollower.adapt import Params, apply_delta
from metafollower.artifact import sha256_bytes
from metafollower.personalize import AdaptationRecord, Outcome
from service.registry import ActiveModel

_EMPTY = "_empty"  # safetensors cannot hold zero tensors; an empty delta stores a marker


def pack_delta(d: Params) -> tuple[bytes, str]:
    tensors = {n: t.contiguous() for n, t in d.items()} or {_EMPTY: torch.zeros(0)}
    data = save_tensors(tensors)
    return data, sha256_bytes(data)


def unpack_delta(data: bytes) -> Params:
    return {n: t for n, t in load_tensors(data).items() if n != _EMPTY}


@dataclass(frozen=True)
class PackedOutcome:
    """An adaptation as the service stores it: the outcome's record and its delta in storage
    form. Plain data: what an adaptation worker process sends back."""

    record: AdaptationRecord
    delta: bytes  # safetensors
    delta_sha256: str

    @classmethod
    def of(cls, outcome: Outcome) -> PackedOutcome:
        data, digest = pack_delta(outcome.delta)
        return cls(outcome.record(), data, digest)


def weights_with_delta(model: ActiveModel, data: bytes | None) -> Params:
    start = model.adapter.start
    return apply_delta(start, unpack_delta(data)) if data else start
