import math

import pytest
import torch

from metafollower.idm import IDM_BOUNDS, IDMParams, equilibrium_gap, idm_accel, squash, unsquash

P = IDMParams(v0=30.0, T=1.5, s0=2.0, a=1.0, b=2.0)


def accel(s: float, v: float, dv: float, p: IDMParams = P) -> float:
    return float(idm_accel(torch.tensor(s), torch.tensor(v), torch.tensor(dv), p.as_tensor()))


def test_idm_matches_hand_computed_values() -> None:
    # s* = 2 + 10·1.5 + 10·2/(2·sqrt(2)) = 17 + 7.0711 = 24.0711; a = 1 − (10/30)^4 − (s*/20)^2
    expected = 1.0 - (10 / 30) ** 4 - (24.071068 / 20.0) ** 2
    assert accel(20.0, 10.0, 2.0) == pytest.approx(expected, rel=1e-5)
    # free road: only the speed term is left
    assert accel(1e6, 15.0, 0.0) == pytest.approx(1.0 - 0.5**4, rel=1e-5)
    # standstill far behind: full acceleration a
    assert accel(1e6, 0.0, 0.0) == pytest.approx(1.0, rel=1e-6)


def test_desired_gap_is_clamped_at_zero() -> None:
    # fast-opening gap: v dv term very negative; s* clamps to 0, leaving only the speed term
    assert accel(5.0, 10.0, -30.0) == pytest.approx(1.0 - (10 / 30) ** 4, rel=1e-5)


def test_equilibrium_gap_gives_zero_acceleration() -> None:
    for v in (0.0, 5.0, 15.0, 25.0):
        gap = equilibrium_gap(v, P)
        assert accel(gap, v, 0.0) == pytest.approx(0.0, abs=1e-5)
    assert equilibrium_gap(0.0, P) == pytest.approx(P.s0)
    assert math.isinf(equilibrium_gap(30.0, P))


def test_squash_stays_inside_bounds_and_inverts() -> None:
    raw = torch.tensor([[-50.0, -1.0, 0.0, 1.0, 50.0]])
    values = squash(raw.T.expand(5, 5).T, IDM_BOUNDS)
    for j, (lo, hi) in enumerate(IDM_BOUNDS.values()):
        assert (values[:, j] >= lo).all() and (values[:, j] <= hi).all()
    inside = P.as_tensor()
    assert torch.allclose(squash(unsquash(inside, IDM_BOUNDS), IDM_BOUNDS), inside, rtol=1e-4)


def test_fused_idm_gradients_match_finite_differences() -> None:
    from torch.autograd import gradcheck, gradgradcheck

    torch.manual_seed(0)
    s = (torch.rand(6, dtype=torch.float64) * 30 + 0.5).requires_grad_()
    v = (torch.rand(6, dtype=torch.float64) * 20 + 0.5).requires_grad_()
    dv = torch.randn(6, dtype=torch.float64).requires_grad_()
    per_sample = (
        P.as_tensor().double().expand(6, 5) * (1 + 0.1 * torch.rand(6, 5, dtype=torch.float64))
    ).requires_grad_()
    shared = P.as_tensor().double().requires_grad_()  # broadcast against the state
    for params in (per_sample, shared):
        args = (s, v, dv, params)
        assert gradcheck(idm_accel, args)
        assert gradgradcheck(idm_accel, args)
