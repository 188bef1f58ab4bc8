"""The model's next acceleration for a set of SUMO vehicles, three ways.

- `StatefulController` (in-process, default): each vehicle keeps its LSTM state between steps;
  all mapped vehicles advance in one batched step of the network (`TorchNet.step`, per-vehicle
  weights [V, ...]). A vehicle's first observation is read `window` times first, as the
  serving rollout holds an initial state for the network's window.
- `WindowController` (in-process): every step re-reads each vehicle's last `history` samples
  through `inference.predict`, exactly what the service's predict route computes.
- `HttpController`: the same histories posted to a running service (`…/predict/batch`, one
  request per driver per step).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from metafollower import inference
from metafollower.model import CarFollower, lag_gains


@dataclass
class Decision:
    accel: np.ndarray  # [n] m/s², as the model commands it (before the simulator's limits)
    params: np.ndarray | None  # [n, P] interpretable parameters, when the model has them


class Controller(Protocol):
    param_names: list[str]

    def step(
        self,
        vehicles: Sequence[str],
        drivers: Sequence[str],
        spacing: np.ndarray,
        speed: np.ndarray,
        leader_speed: np.ndarray,
    ) -> Decision: ...

    def forget(self, vehicle: str) -> None: ...


class StatefulController:
    """LSTM state per vehicle, kept between steps.

    The carry is whatever `TorchNet.initial_carry` makes (a tuple of tensors [V, 1, ...]); each
    vehicle keeps its own slice, so the stepping does not depend on what the state holds.
    """

    def __init__(self, model: CarFollower, weights: dict[str, inference.Weights]):
        self.model = model
        self.weights = weights  # driver key → weights
        self.window = model.config.history
        self.param_names = list(model.config.bounds) if model.config.kind == "lstm_idm" else []
        self._state: dict[str, tuple[torch.Tensor, ...]] = {}
        self._stacked: tuple[tuple[str, ...], Any] | None = None
        # the model's acceleration lag (fixed or each driver's): a vehicle's previous one held
        self._lagged = model.config.lag > 0 or model.config.lag_index >= 0
        self._applied: dict[str, float] = {}

    def forget(self, vehicle: str) -> None:
        self._state.pop(vehicle, None)
        self._applied.pop(vehicle, None)

    def _bound(self, drivers: tuple[str, ...]) -> Any:
        if self._stacked is None or self._stacked[0] != drivers:
            names = self.weights[drivers[0]].tensors
            stacked = {
                n: torch.stack([self.weights[d].tensors[n].detach() for d in drivers])
                for n in names
            }
            self._stacked = (drivers, self.model.torch_net(stacked))
        return self._stacked[1]

    @torch.no_grad()
    def step(self, vehicles, drivers, spacing, speed, leader_speed) -> Decision:
        bound = self._bound(tuple(drivers))
        n = len(vehicles)
        s = torch.as_tensor(np.asarray(spacing, np.float32)).reshape(-1, 1)
        v = torch.as_tensor(np.asarray(speed, np.float32)).reshape(-1, 1)
        vl = torch.as_tensor(np.asarray(leader_speed, np.float32)).reshape(-1, 1)
        fresh = [i for i, veh in enumerate(vehicles) if veh not in self._state]
        zero = tuple(bound.initial_carry((n, 1)))  # [V, 1, ...] per part
        carry = tuple(
            torch.stack(
                [
                    self._state[veh][k] if veh in self._state else part[i]
                    for i, veh in enumerate(vehicles)
                ]
            )
            for k, part in enumerate(zero)
        )
        if fresh:  # warm start: the first observation held for the window's first L−1 steps
            mask = torch.zeros(n, dtype=torch.bool)
            mask[fresh] = True
            for _ in range(self.window - 1):
                _, stepped, _ = bound.step(s, v, vl, carry)
                carry = tuple(
                    torch.where(mask.view(-1, *([1] * (new.dim() - 1))), new, old)
                    for new, old in zip(stepped, carry, strict=True)
                )
        a, carry, p = bound.step(s, v, vl, carry)
        for i, veh in enumerate(vehicles):
            self._state[veh] = tuple(part[i] for part in carry)
        params = None if p is None else p[:, 0].numpy().astype(np.float64)
        law = a[:, 0].numpy().astype(np.float64)
        return Decision(self._through_lag(vehicles, law, params), params)

    def _through_lag(
        self, vehicles: Sequence[str], law: np.ndarray, params: np.ndarray | None
    ) -> np.ndarray:
        """With a lag, each vehicle's acceleration moves from its previous one towards the
        law's (a vehicle's first step: the law's, as a closed loop after a 1-sample warm-up)."""
        if not self._lagged:
            return law
        gains = lag_gains(self.model.config, params, len(vehicles), self.model.config.dt)
        out = law.copy()
        for i, veh in enumerate(vehicles):
            prev = self._applied.get(veh)
            if prev is not None:
                out[i] = prev + gains[i] * (law[i] - prev)
            self._applied[veh] = float(out[i])
        return out


class _Histories:
    def __init__(self, length: int):
        self.length = length
        self._h: dict[str, tuple[deque, deque, deque]] = {}

    def push(self, vehicle: str, s: float, v: float, vl: float) -> tuple[deque, deque, deque]:
        h = self._h.get(vehicle)
        if h is None:
            h = self._h[vehicle] = tuple(deque(maxlen=self.length) for _ in range(3))  # type: ignore[assignment]
        assert h is not None
        h[0].append(float(s))
        h[1].append(float(v))
        h[2].append(float(vl))
        return h

    def forget(self, vehicle: str) -> None:
        self._h.pop(vehicle, None)


class WindowController:
    """In-process `inference.predict` on each vehicle's last `history` samples."""

    def __init__(self, model: CarFollower, weights: dict[str, inference.Weights], history: int):
        self.model, self.weights = model, weights
        self.param_names = list(model.config.bounds) if model.config.kind == "lstm_idm" else []
        self.hist = _Histories(history)

    def forget(self, vehicle: str) -> None:
        self.hist.forget(vehicle)

    def step(self, vehicles, drivers, spacing, speed, leader_speed) -> Decision:
        n = len(vehicles)
        accel = np.zeros(n)
        params: np.ndarray | None = None
        groups: dict[str, list[int]] = {}
        hs = []
        for i, veh in enumerate(vehicles):
            hs.append(self.hist.push(veh, spacing[i], speed[i], leader_speed[i]))
            groups.setdefault(drivers[i], []).append(i)
        for d, idx in groups.items():
            histories = [
                inference.History(list(hs[i][0]), list(hs[i][1]), list(hs[i][2])) for i in idx
            ]
            a, p = inference.predict(
                self.model, self.weights[d], histories, dt=self.model.config.dt
            )
            accel[idx] = a
            if p is not None:
                if params is None:
                    params = np.zeros((n, p.shape[-1]))
                params[idx] = p
        return Decision(accel, params)


class HttpController:
    """The service's `predict/batch`, one request per driver and step (fleet = the key's)."""

    def __init__(
        self,
        url: str,
        *,
        api_key: str | None,
        history: int,
        dt: float,
        timeout: float = 10.0,
        client: Any = None,
    ):
        import httpx

        self.headers = {"X-API-Key": api_key} if api_key else {}
        self.client = client or httpx.Client(base_url=url.rstrip("/"), timeout=timeout)
        self.hist = _Histories(history)
        self.dt = dt
        self.param_names: list[str] = []

    def forget(self, vehicle: str) -> None:
        self.hist.forget(vehicle)

    def close(self) -> None:
        self.client.close()

    def step(self, vehicles, drivers, spacing, speed, leader_speed) -> Decision:
        n = len(vehicles)
        accel = np.zeros(n)
        params: np.ndarray | None = None
        groups: dict[str, list[int]] = {}
        hs = []
        for i, veh in enumerate(vehicles):
            hs.append(self.hist.push(veh, max(spacing[i], 0.01), speed[i], leader_speed[i]))
            groups.setdefault(drivers[i], []).append(i)
        for d, idx in groups.items():
            driver = d.split("/", 1)[1] if "/" in d else d
            body = {
                "histories": [
                    {
                        "dt": self.dt,
                        "spacing": list(hs[i][0]),
                        "follower_speed": list(hs[i][1]),
                        "leader_speed": list(hs[i][2]),
                    }
                    for i in idx
                ]
            }
            r = self.client.post(
                f"/v1/drivers/{driver}/predict/batch", json=body, headers=self.headers
            )
            if r.status_code != 200:
                raise RuntimeError(f"service answered {r.status_code} for {d}: {r.text[:300]}")
            preds = r.json()["predictions"]
            for i, pr in zip(idx, preds, strict=True):
                accel[i] = pr["acceleration"]
                if pr.get("idm_params"):
                    if params is None:
                        self.param_names = list(pr["idm_params"])
                        params = np.zeros((n, len(self.param_names)))
                    params[i] = [pr["idm_params"][k] for k in self.param_names]
        return Decision(accel, params)
