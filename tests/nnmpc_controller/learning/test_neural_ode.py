"""The neural ODE: analytic Jacobians, dataset windows and split, makima warm start, training, artifacts."""

from __future__ import annotations

import functools
import json
import operator
import shutil

import numpy as np
import pytest
import torch

from nnmpc_controller.control.models import PhysicsModel
from nnmpc_controller.flight import Flight
from nnmpc_controller.learning.artifact import ModelArtifactError, load_artifact, load_network, save_artifact
from nnmpc_controller.learning.dataset import (
    DatasetError,
    cut_windows,
    fingerprint,
    makima_derivatives,
    segments,
    split_by_flight,
    split_keeping,
)
from nnmpc_controller.learning.neural_ode import (
    ModelConfig,
    NeuralModel,
    Normalisation,
    RigidBody,
    build_network,
    network_pairs,
)
from nnmpc_controller.learning.training import TrainConfig, train
from numdiff import central_differences
from quad_common import QuadParams, hover_state, state_derivative
from quad_common.errors import ConfigError
from quad_common.vehicle import load_vehicle

RNG = np.random.default_rng(3)


# the residual structure's rigid body: the Hummingbird's (its own mixer, any layout)
RIGID = RigidBody.of_params(load_vehicle("hummingbird").to_quad_params())


def random_network(structure: str, hidden=(24, 32, 16), seed: int = 0):
    torch.manual_seed(seed)
    cfg = ModelConfig(structure, hidden, rigid_body=RIGID if structure == "residual" else None)
    norm = Normalisation(
        tuple(RNG.normal(0, 0.3, cfg.n_features)),
        tuple(RNG.uniform(0.5, 2, cfg.n_features)),
        tuple(RNG.normal(0, 1, cfg.n_outputs)),
        tuple(RNG.uniform(0.5, 3, cfg.n_outputs)),
    )
    return build_network(cfg, norm)


def random_states(n: int) -> tuple[np.ndarray, np.ndarray]:
    x = RNG.normal(0, 1, (n, 12))
    x[:, 3:5] *= 0.4  # keep away from the Euler singularity
    return x, RNG.uniform(0, 9, (n, 4))


@pytest.mark.parametrize("structure", ["blackbox", "graybox", "residual"])
def test_analytic_jacobians_match_finite_differences(structure: str) -> None:
    model = NeuralModel.from_network(random_network(structure))
    xs, us = random_states(6)
    a, b = model.jacobians(xs, us)
    assert a.shape == (6, 12, 12) and b.shape == (6, 12, 4)
    for x, u, a_i, b_i in zip(xs, us, a, b):
        a_fd, b_fd = central_differences(model.f, x, u)
        scale = max(np.abs(a_fd).max(), np.abs(b_fd).max())
        assert np.abs(a_i - a_fd).max() < 1e-7 * scale
        assert np.abs(b_i - b_fd).max() < 1e-7 * scale
    # position is not a feature: df/dp = 0 exactly, as for the true model
    assert np.all(a[:, :, 0:3] == 0.0)  # kinematics included: nothing depends on position


@pytest.mark.parametrize("structure", ["blackbox", "graybox"])
def test_tangents_and_weighted_hessian_match_finite_differences(structure: str) -> None:
    # The forward-mode pass the nonlinear MPC uses: its network outputs are f's (same
    # operations, same batch), its kinematics f's to rounding (the factored form), its
    # tangent the reverse-mode Jacobian, and d2(alpha^T f)/dzeta2 the central difference
    # of the gradient alpha^T (df/dzeta).
    model = NeuralModel.from_network(random_network(structure))
    xs, us = random_states(5)
    zeta = np.concatenate([xs, us], 1)
    f, df, tangents = model.f_and_tangents(zeta)
    assert f.shape == (5, 12) and df.shape == (5, 12, 16)
    rows = slice(0, 12) if structure == "blackbox" else slice(6, 12)
    np.testing.assert_array_equal(f[:, rows], model.f(xs, us)[:, rows])
    np.testing.assert_allclose(f, model.f(xs, us), rtol=1e-15, atol=1e-15)
    a, b = model.jacobians(xs, us)  # the float64 reverse mode
    np.testing.assert_allclose(df, np.concatenate([a, b], 2), rtol=0, atol=1e-12 * max(1.0, np.abs(df).max()))
    alpha = RNG.normal(0, 1, (5, 12))
    hess = model.weighted_hessian(tangents, alpha)
    assert hess.shape == (5, 16, 16)
    np.testing.assert_allclose(hess, hess.transpose(0, 2, 1), rtol=0, atol=1e-12 * max(1.0, np.abs(hess).max()))
    for i in range(5):

        def gradient(x: np.ndarray, u: np.ndarray, i: int = i) -> np.ndarray:
            return alpha[i] @ model.f_and_tangents(np.concatenate([x, u])[None, :])[1][0]

        h_x, h_u = central_differences(gradient, xs[i], us[i])
        want = np.hstack([h_x, h_u])
        assert np.abs(hess[i] - want).max() < 1e-6 * max(1.0, np.abs(want).max())
    assert np.all(hess[:, 0:3, :] == 0.0) and np.all(hess[:, :, 0:3] == 0.0)  # position is not a feature


@pytest.mark.parametrize("structure", ["blackbox", "graybox", "residual"])
def test_numpy_model_is_the_torch_network(structure: str) -> None:
    net = random_network(structure)
    model = NeuralModel.from_network(net)
    xs, us = random_states(50)
    with torch.no_grad():
        ref = net(torch.tensor(xs, dtype=torch.float32), torch.tensor(us, dtype=torch.float32)).double().numpy()
    out = model.f(xs, us)
    assert np.abs(out - ref).max() < 1e-4 * max(1.0, np.abs(ref).max())
    f, a, b = model.f_and_jacobians(xs[0], us[0])  # a single state works too
    assert f.shape == (12,) and a.shape == (12, 12) and b.shape == (12, 4)
    assert np.allclose(f, out[0])


def test_graybox_kinematics_are_exact() -> None:
    model = NeuralModel.from_network(random_network("graybox"))
    x, u = random_states(20)
    ref = state_derivative(x, u, QuadParams())
    assert np.allclose(model.f(x, u)[:, 0:6], ref[:, 0:6], atol=1e-12)


def test_physics_model_jacobians_match_the_analytic_hover_linearisation() -> None:
    p = QuadParams(A_k=0.0)
    a, b = PhysicsModel(p).jacobians(hover_state((0, 0, 3)), np.full(4, p.hover_input))
    assert np.allclose(a[6, 4], p.g, atol=1e-6) and np.allclose(
        a[7, 3], -p.g, atol=1e-6
    )  # vx_dot = g theta, vy_dot = -g phi
    assert np.allclose(a[0:3, 6:9], np.eye(3), atol=1e-9)
    assert np.allclose(b[8], p.k / p.m, atol=1e-6)  # vz_dot = k sum(u) / m
    assert np.allclose(b[9], [0, -p.l * p.k / p.Ixx, 0, p.l * p.k / p.Ixx], atol=1e-6)


# ---------------------------------------------------------------- dataset


def synthetic_flight(name: str, n: int = 40, dt: float = 0.1) -> tuple:
    t = np.arange(n) * dt
    states = np.zeros((n, 12))
    states[:, 2] = 3.0
    states[:, 0] = np.arange(n)  # tick index in x: windows are easy to check
    cmds = np.tile(np.arange(n)[:, None] + 0.5, (1, 4))
    return t, states, cmds


def test_windows_are_consecutive_ticks_with_the_inputs_between_them() -> None:
    fl = Flight(*synthetic_flight("a", 40), name="a")
    w = cut_windows([fl], 11, stride=3)
    assert w.states.shape == (10, 11, 12) and w.inputs.shape == (10, 10, 4)  # starts 0, 3, ..., 27
    assert np.array_equal(w.states[2, :, 0], np.arange(6, 17))
    assert np.array_equal(w.inputs[2, :, 0], np.arange(6, 16) + 0.5)  # u_k held from x_k to x_k+1


def test_a_window_never_crosses_a_gap_nan_or_ground_contact() -> None:
    t, states, cmds = synthetic_flight("a", 40)
    states[10, 5] = np.nan  # non-finite state at tick 10
    cmds[25] = np.nan  # no command at tick 25
    states[33:, 2] = 0.05  # on the ground from tick 33
    fl = Flight(t, states, cmds, name="a")
    spans = [(int(s[1][0, 0]), int(s[1][-1, 0])) for s in segments(fl)]
    assert spans == [(0, 9), (11, 25), (26, 32)]
    w = cut_windows([fl], 5)
    for win in w.states[:, :, 0]:
        assert np.array_equal(np.diff(win), np.ones(4))
        assert not ({10, 33} & set(win.astype(int)))
    assert len(w) == (10 - 4) + (15 - 4) + (7 - 4)
    with pytest.raises(DatasetError, match="no window of 20 ticks fits"):
        cut_windows([fl], 20)


def test_split_is_by_flight_deterministic_and_disjoint() -> None:
    flights = [Flight(*synthetic_flight(f"f{i}"), name=f"f{i}") for i in range(10)]
    split = split_by_flight(flights, seed=4)
    names = split.names()
    assert sorted(functools.reduce(operator.iadd, names.values(), [])) == sorted(f.name for f in flights)
    assert len(names["validation"]) >= 1 and len(names["test"]) >= 1
    assert split_by_flight(list(reversed(flights)), seed=4).names() == names  # order of the input does not matter
    assert split_by_flight(flights, seed=5).names() != names
    with pytest.raises(DatasetError, match="at least 3"):
        split_by_flight(flights[:2])


def distinct_flights(n: int, prefix: str = "f") -> list[Flight]:
    out = []
    for i in range(n):
        t, s, c = synthetic_flight(f"{prefix}{i}")
        s[:, 1] = i  # each its own arrays, so its own fingerprint
        out.append(Flight(t, s, c, name=f"{prefix}{i}"))
    return out


def test_fine_tuning_split_keeps_the_starting_roles_and_splits_new_flights_alone() -> None:
    old = distinct_flights(10)
    start = split_by_flight(old, seed=4)
    roles = {
        fingerprint([f], names=False): role for role in ("train", "validation", "test") for f in getattr(start, role)
    }
    new = distinct_flights(20, "n")[10:]  # other arrays than the old ten
    renamed = [Flight(f.t, f.states, f.commands, name="moved/" + f.name) for f in old]  # found by arrays, not name
    kept = split_keeping([*renamed, *new], roles, seed=4)
    by_name = {
        role: {f.name.removeprefix("moved/") for f in getattr(kept, role)} for role in ("train", "validation", "test")
    }
    drawn = split_by_flight(new, seed=4).names()
    for role in ("train", "validation", "test"):
        assert by_name[role] == {f.name for f in getattr(start, role)} | set(drawn[role])
    # none of the starting model's training flights is validated or tested on
    assert not by_name["train"] & (by_name["validation"] | by_name["test"])
    # two new flights are too few to draw from: both are trained on
    two = split_keeping([*old, *new[:2]], roles)
    assert {f.name for f in two.train} == {f.name for f in start.train} | {new[0].name, new[1].name}
    assert two.validation == tuple(sorted(start.validation, key=lambda f: f.name))
    with pytest.raises(DatasetError, match="no validation flight"):
        split_keeping([*start.train, *new[:2]], roles)
    with pytest.raises(DatasetError, match="unknown split role"):
        split_keeping(old, {next(iter(roles)): "holdout"})


def test_fingerprint_changes_with_any_value() -> None:
    t, s, c = synthetic_flight("a")
    base = fingerprint([Flight(t, s, c, name="a")])
    s2 = s.copy()
    s2[7, 8] += 1e-12
    assert fingerprint([Flight(t, s2, c, name="a")]) != base
    assert fingerprint([Flight(t, s, c, name="a")]) == base


def test_makima_warm_start_targets_pair_each_input_with_its_own_tick() -> None:
    t = np.arange(0, 10, 0.1)
    states = np.zeros((len(t), 12))
    states[:, 2] = 3 + np.sin(t)
    states[:, 8] = np.cos(t)
    fl = Flight(t, states, np.ones((len(t), 4)), name="s")
    xs, us, ds = makima_derivatives(fl)
    assert len(xs) == len(t) - 1 and us.shape == (len(t) - 1, 4)
    mid = t[:-1] + 0.05
    # the state is the makima interpolant at mid-tick: O(h^4)-accurate on a smooth curve
    assert np.abs(xs[:, 2] - (3 + np.sin(mid))).max() < 2e-3
    # the derivative is the tick's mean rate, which for sin is sin'(mid) * sinc(h/2)
    assert np.abs(ds[:, 2] - np.cos(mid) * np.sin(0.05) / 0.05).max() < 1e-9
    # with piecewise-constant inputs it is exactly what u_k did: a ramp whose slope jumps every tick
    slopes = np.random.default_rng(0).normal(0, 1, len(t) - 1)
    states[:, 6] = np.concatenate([[0.0], np.cumsum(slopes * 0.1)])
    _, _, ds = makima_derivatives(Flight(t, states, np.ones((len(t), 4)), name="r"))
    assert np.abs(ds[:, 6] - slopes).max() < 1e-12


# ---------------------------------------------------------------- training a known system

A_TRUE = np.zeros((12, 12))
B_TRUE = np.zeros((12, 4))
for i, j, v in (
    (3, 9, 1.0),
    (4, 10, 1.0),
    (5, 11, 1.0),
    (6, 6, -0.5),
    (7, 7, -0.5),
    (8, 8, -0.5),
    (9, 3, -2.0),
    (10, 4, -2.0),
    (11, 5, -1.0),
    (9, 9, -0.8),
    (10, 10, -0.8),
    (11, 11, -0.8),
    (0, 6, 1.0),
    (1, 7, 1.0),
    (2, 8, 1.0),
    (6, 4, 1.5),
):
    A_TRUE[i, j] = v
B_TRUE[6] = [0.2, 0, -0.2, 0]
B_TRUE[7] = [0, 0.2, 0, -0.2]
B_TRUE[8] = 0.5
B_TRUE[9] = [0, -0.3, 0, 0.3]
B_TRUE[10] = [-0.3, 0, 0.3, 0]
B_TRUE[11] = [-0.2, 0.2, -0.2, 0.2]
U0 = np.full(4, 4.0)


def linear_flights(n_flights: int, n: int = 200, dt: float = 0.1) -> list:
    """x_dot = A x + B (u - u0), simulated exactly (matrix exponential, inputs held per tick)."""
    from scipy.linalg import expm

    m = np.zeros((17, 17))
    m[:12, :12], m[:12, 12:16], m[:12, 16] = A_TRUE, B_TRUE, -B_TRUE @ U0
    phi = expm(m * dt)
    flights = []
    rng = np.random.default_rng(11)
    for f in range(n_flights):
        x = np.zeros(12)
        x[2] = 5.0
        xs, us = [], []
        for _ in range(n):
            u = U0 + rng.normal(0, 1.0, 4)
            xs.append(x)
            us.append(u)
            x = phi[:12, :12] @ x + phi[:12, 12:16] @ u + phi[:12, 16]
        flights.append(Flight(np.arange(n) * dt, np.array(xs), np.array(us), name=f"lin{f}"))
    return flights


def _small_config(structure: str, **changes: object) -> TrainConfig:
    """A small training of ``structure`` for the tests: hidden (32, 32), window 11 after l = 2, one thread."""
    base: dict[str, object] = {"hidden": (32, 32), "window": 11, "curriculum": (2,), "learning_rate": 3e-3}
    return TrainConfig(structure=structure, threads=1, **{**base, **changes})  # type: ignore[arg-type]


def test_training_recovers_a_known_linear_ode() -> None:
    flights = linear_flights(4)
    cfg = _small_config("blackbox", warm_start_steps=300, max_minutes=0.6, max_epochs=600, patience=40)
    res = train(flights[:3], flights[3:], cfg, progress=False)
    model = NeuralModel.from_network(res.net)
    x = np.zeros(12)
    x[2] = 5.0
    a, b = model.jacobians(x, U0)
    # Tolerance: 15 % of the largest true entry, for a small tanh net trained for under a minute
    # (measured: 10 % for A, 10 % for B; a zero or sign-flipped model is off by 100 %).
    assert np.abs(a - A_TRUE).max() < 0.15 * np.abs(A_TRUE).max(), np.abs(a - A_TRUE).max()
    assert np.abs(b - B_TRUE).max() < 0.15 * np.abs(B_TRUE).max(), np.abs(b - B_TRUE).max()
    assert res.best_validation < 0.05
    assert [h["phase"] for h in res.history if h["epoch"] == -1] == ["warm_start", "l=2", "l=11"]


def test_makima_warm_start_alone_recovers_the_linear_system() -> None:
    """Warm start only (no window training): A within 25 % and B within 20 % of their largest entries.

    Measured: 0.32 of 2.0 for A and 0.07 of 0.5 for B; pairing the interpolant's
    derivative at the ticks with u_k instead gave an A error of 11.9.
    """
    flights = linear_flights(3)
    cfg = TrainConfig(
        structure="blackbox", hidden=(32, 32), window=2, curriculum=(), warm_start_steps=1500, max_epochs=0, threads=1
    )
    res = train(flights[:2], flights[2:], cfg, progress=False)
    x = np.zeros(12)
    x[2] = 5.0
    a, b = NeuralModel.from_network(res.net).jacobians(x, U0)
    assert np.abs(a - A_TRUE).max() < 0.25 * np.abs(A_TRUE).max(), np.abs(a - A_TRUE).max()
    assert np.abs(b - B_TRUE).max() < 0.2 * np.abs(B_TRUE).max(), np.abs(b - B_TRUE).max()


# ---------------------------------------------------------------- artifacts


def saved(tmp_path, structure="graybox"):
    net = random_network(structure)
    return save_artifact(
        tmp_path / "m", net, dt=0.1, substeps=1, data={"fingerprint_sha256": "x"}, training={"window": 51}
    ), net


def test_artifact_round_trip(tmp_path) -> None:
    path, net = saved(tmp_path)
    loaded = load_artifact(path)
    xs, us = random_states(10)
    assert np.allclose(loaded.model.f(xs, us), NeuralModel.from_network(net).f(xs, us), rtol=0, atol=1e-12)
    assert loaded.model_id.startswith("graybox-") and loaded.dt == 0.1 and loaded.substeps == 1
    meta = json.loads((path / "model.json").read_text())
    assert meta["state_names"][0] == "x" and meta["input_names"] == ["u1", "u2", "u3", "u4"]
    assert meta["architecture"]["hidden"] == [24, 32, 16] and meta["data"]["fingerprint_sha256"] == "x"


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda p: shutil.rmtree(p), "no such folder"),
        (lambda p: (p / "model.json").unlink(), "model.json is missing"),
        (lambda p: (p / "model.json").write_text("{not json"), "not valid JSON"),
        (lambda p: (p / "weights.pt").unlink(), "weights.pt is missing"),
        (
            lambda p: (p / "weights.pt").write_bytes((p / "weights.pt").read_bytes()[:-10] + b"0123456789"),
            "corrupt or swapped",
        ),
        (lambda p: _edit(p, state_names=["a"] * 12), "state names"),
        (lambda p: _edit(p, version=99), "version 99"),
        (lambda p: _edit(p, format="other"), "format"),
        (lambda p: _edit_arch(p, hidden=[24, 32, 17]), "do not fit the architecture"),
        (lambda p: _edit_arch(p, structure="whitebox"), "structure 'whitebox'"),
        (lambda p: _edit(p, dt=-1), "dt -1"),
        (lambda p: _edit_norm(p, in_std=[0.0] * 13), "std must be > 0"),
        (lambda p: _edit_norm(p, out_mean=[1.0] * 7), "out_mean: 7 values"),
        (lambda p: _edit(p, state_names=5), "state names 5"),
        (lambda p: _edit(p, dt=True), "dt True"),
        (lambda p: _edit(p, substeps=True), "substeps True"),
        (lambda p: _edit_arch(p, hidden=[24, 32, 16.5]), "list of integers"),
        (lambda p: _edit(p, weights_file="../elsewhere.pt"), "inside the folder"),
        (lambda p: _edit(p, normalisation="none"), "normalisation needs lists"),
        (lambda p: _edit(p, architecture=[1, 2]), "architecture is not an object"),
    ],
)
@pytest.mark.parametrize("cached", [False, True], ids=["first-load", "layers-cached"])
def test_artifact_errors_name_the_problem(tmp_path, monkeypatch, damage, message, cached) -> None:
    """The same error whether or not the layer cache holds these weights from an earlier load."""
    monkeypatch.setenv("NNMPC_CACHE_DIR", str(tmp_path / "cache"))
    path, _ = saved(tmp_path)
    if cached:
        load_artifact(path)
        assert len(list((tmp_path / "cache" / "layers").glob("*.npz"))) == 1
    damage(path)
    with pytest.raises(ModelArtifactError, match=message) as info:
        load_artifact(path)
    assert str(path) in str(info.value)


def test_a_failed_save_leaves_no_half_written_model(tmp_path) -> None:
    path, _net = saved(tmp_path)
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    with pytest.raises(ModelArtifactError, match="non-finite"):
        save_artifact(
            path, random_network("graybox", seed=9), dt=0.1, substeps=1, data={}, training={"loss": float("nan")}
        )
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before  # the old model is intact and loads
    load_artifact(path)


def test_non_finite_weights_are_refused(tmp_path) -> None:
    net = random_network("blackbox")
    with torch.no_grad():
        net.mlp[0].weight[0, 0] = float("nan")
    path = save_artifact(tmp_path / "nan", net, dt=0.1, substeps=1, data={}, training={})
    with pytest.raises(ModelArtifactError, match="non-finite weights"):
        load_artifact(path)


def test_one_input_broadcasts_over_a_batch_of_states() -> None:
    model = NeuralModel.from_network(random_network("graybox"))
    xs, us = random_states(3)
    f, a, b = model.f_and_jacobians(xs, us[0])
    assert f.shape == (3, 12) and a.shape == (3, 12, 12) and b.shape == (3, 12, 4)
    assert np.allclose(model.f(xs, us[0])[1], model.f(xs[1], us[0]))


def test_open_loop_errors_count_blown_up_predictions_instead_of_averaging_them() -> None:
    import json

    from nnmpc_controller.learning.evaluation import open_loop_errors

    class Exploding:
        def predict(self, x0, inputs, dt, substeps=1):
            out = np.repeat(x0[:, None], inputs.shape[1] + 1, 1)
            out[::2, 5:] = np.inf  # every other start blows up after half a second
            return out

    flights = [Flight(*synthetic_flight("a", 60), name="a")]
    stats = open_loop_errors(Exploding(), flights, (0.5, 1.0))
    assert stats["n_starts"] == 50  # 60 ticks, 10 of them needed after each start
    assert (
        stats["position"]["1"]["n_nonfinite"] == 25 and stats["position"]["1"]["mean"] == 10.0
    )  # the rest stood still while x moved 10 m
    assert stats["position"]["0.5"]["n_nonfinite"] == 25
    json.dumps(stats, allow_nan=False)  # valid JSON


def test_a_cached_load_is_the_full_load_bit_for_bit_and_needs_no_torch(tmp_path, monkeypatch) -> None:
    import subprocess
    import sys

    monkeypatch.setenv("NNMPC_CACHE_DIR", str(tmp_path / "cache"))
    path, _ = saved(tmp_path)
    full = load_artifact(path).model  # checks the weights through torch, then caches the float64 layers
    again = load_artifact(path).model
    assert all(np.array_equal(a, b) for a, b in zip(full.weights + full.biases, again.weights + again.biases))
    assert again.norm == full.norm and again.model_id == full.model_id
    code = f"import sys; from nnmpc_controller.learning.artifact import load_artifact; load_artifact({str(path)!r}); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    (tmp_path / "cache" / "layers").joinpath(
        f"{json.loads((path / 'model.json').read_text())['weights_sha256']}.npz"
    ).write_bytes(b"junk")
    assert np.array_equal(load_artifact(path).model.weights[0], full.weights[0])  # an unreadable cache: a full load


def test_swapped_weights_with_a_fixed_up_hash_still_fail_on_the_normalisation(tmp_path) -> None:
    path, _ = saved(tmp_path)
    other = random_network("graybox", seed=5)  # same shapes, different normalisation buffers
    torch.save(other.state_dict(), path / "weights.pt")
    import hashlib

    _edit(path, weights_sha256=hashlib.sha256((path / "weights.pt").read_bytes()).hexdigest())
    with pytest.raises(ModelArtifactError, match="buffer disagrees"):
        load_network(path)


def _edit(path, **changes) -> None:
    meta = json.loads((path / "model.json").read_text())
    meta.update(changes)
    (path / "model.json").write_text(json.dumps(meta))


def _edit_arch(path, **changes) -> None:
    meta = json.loads((path / "model.json").read_text())
    meta["architecture"].update(changes)
    (path / "model.json").write_text(json.dumps(meta))


def _edit_norm(path, **changes) -> None:
    meta = json.loads((path / "model.json").read_text())
    meta["normalisation"].update(changes)
    (path / "model.json").write_text(json.dumps(meta))


def test_a_diverging_phase_is_undone_not_kept() -> None:
    """At an absurd learning rate every epoch blows up: each is undone, the rate halved, and the result is never worse."""
    flights = linear_flights(3, n=60)
    base = TrainConfig(
        structure="blackbox",
        hidden=(16,),
        window=11,
        curriculum=(2,),
        warm_start_steps=200,
        max_epochs=20,
        patience=20,
        threads=1,
        max_minutes=0.3,
    )
    calm = train(flights[:2], flights[2:], base, progress=False)
    wild = train(
        flights[:2],
        flights[2:],
        TrainConfig(**{**base.__dict__, "final_lr_factor": 1.0, "learning_rate": 0.5, "max_backtracks": 3}),
        progress=False,
    )
    final = [h for h in wild.history if h["phase"] == "l=11"]
    assert any(h.get("backtracked") for h in final)
    start = final[0]["validation"]  # epoch 0: where the phase began
    assert wild.best_validation <= start and np.isfinite(wild.best_validation)
    assert np.isfinite(calm.best_validation)


def test_fine_tuning_starts_from_the_given_model_and_keeps_its_normalisation(tmp_path) -> None:
    """`nnmpc train --init`: the weights and normalisation of the model given, no warm start, then window training."""
    import torch

    flights = linear_flights(3, n=60)
    base_cfg = TrainConfig(
        structure="blackbox",
        hidden=(16,),
        window=11,
        curriculum=(2,),
        warm_start_steps=200,
        max_epochs=3,
        threads=1,
        max_minutes=0.3,
    )
    base = train(flights[:2], flights[2:], base_cfg, progress=False)
    path = save_artifact(
        tmp_path / "base", base.net, dt=0.1, substeps=1, data={"fingerprint_sha256": "x"}, training={"window": 11}
    )
    same = TrainConfig(**{**base_cfg.__dict__, "init": str(path), "curriculum": (), "max_epochs": 0})
    untouched = train(flights[:2], flights[2:], same, progress=False)
    for name, value in base.net.state_dict().items():  # weights and normalisation buffers alike
        assert torch.equal(untouched.net.state_dict()[name], value), name
    assert untouched.history[0] == {"phase": "warm_start", "epoch": -1, "train": None, "init": str(path)}
    tuned = train(flights[:2], flights[2:], TrainConfig(**{**same.__dict__, "max_epochs": 5}), progress=False)
    phase = [h for h in tuned.history if h["phase"] == "l=11"]
    assert phase[0]["validation"] == pytest.approx(
        base.best_validation, rel=1e-5
    )  # it starts where the base model ended
    assert tuned.best_validation <= phase[0]["validation"]
    with pytest.raises(ValueError, match=r"--init .*hidden \[16\].*hidden \[8\]"):
        train(flights[:2], flights[2:], TrainConfig(**{**same.__dict__, "hidden": (8,)}), progress=False)


def test_the_warm_up_scales_adam_s_first_steps_and_leaves_the_schedule_s_rate() -> None:
    """Adam's first step moves each weight by the rate times sign(g) (m/sqrt(v) = g/|g|): at factor 1/4, a quarter."""
    import torch

    from nnmpc_controller.errors import ConfigError
    from nnmpc_controller.learning.training import _warmed_step

    w = torch.tensor([1.0, -2.0, 0.5], requires_grad=True)
    opt = torch.optim.Adam([w], lr=0.1, eps=1e-12)
    (3.0 * w[0] - 0.001 * w[1] + 0.0 * w[2]).backward()
    _warmed_step(opt, 0.25)
    assert w.detach().tolist() == pytest.approx([1.0 - 0.025, -2.0 + 0.025, 0.5], abs=1e-7)
    assert opt.param_groups[0]["lr"] == 0.1  # the plateau schedule's rate is untouched
    with pytest.raises(ConfigError, match="lr_warmup_batches=-1"):
        TrainConfig(lr_warmup_batches=-1)
    flights = linear_flights(3, n=60)
    cfg = TrainConfig(structure="blackbox", hidden=(16,), window=11, curriculum=(), warm_start_steps=200)
    cfg = TrainConfig(**{**cfg.__dict__, "max_epochs": 2, "threads": 1, "max_minutes": 0.3})
    plain = train(flights[:2], flights[2:], cfg, progress=False)
    warmed = train(flights[:2], flights[2:], TrainConfig(**{**cfg.__dict__, "lr_warmup_batches": 3}), progress=False)
    start = [h["validation"] for h in (plain.history[1], warmed.history[1])]
    assert start[0] == start[1]  # the same warm start; the epochs after it differ
    assert [h.get("train") for h in plain.history[2:4]] != [h.get("train") for h in warmed.history[2:4]]


@pytest.mark.parametrize("structure", ["graybox", "blackbox", "residual"])
def test_the_mpc_s_fused_pass_equals_the_float64_jacobians_to_float32_precision(structure: str) -> None:
    """f_and_jacobians (the cascade's every tick) runs its reverse pass in float32: f is the float64 f exactly,
    A and B within 2e-6 of the largest entry of jacobians' float64 ones."""
    from nnmpc_controller.learning.neural_ode import ModelConfig, NeuralModel, Normalisation, build_network

    rng = np.random.default_rng(5)
    config = ModelConfig(structure=structure, rigid_body=RIGID if structure == "residual" else None)
    norm = Normalisation.fit(rng.normal(size=(64, config.n_features)), rng.normal(size=(64, config.n_outputs)))
    model = NeuralModel.from_network(build_network(config, norm))
    x, u = rng.normal(size=(51, 12)) * 0.5, rng.uniform(2.0, 7.0, (51, 4))
    f, a32, b32 = model.f_and_jacobians(x, u)
    a, b = model.jacobians(x, u)
    assert np.array_equal(f, model.f(x, u))
    assert a32.dtype == np.float64 and b32.dtype == np.float64
    for fast, exact in ((a32, a), (b32, b)):
        assert np.abs(fast - exact).max() <= 2e-6 * np.abs(exact).max()
        assert not np.array_equal(fast, exact)  # the float32 pass is the one that ran


# ---------------------------------------------------------------- the residual structure


def _silent_residual_model() -> NeuralModel:
    """A residual model whose network outputs zero everywhere: its f must be the rigid body's."""
    net = random_network("residual")
    with torch.no_grad():
        net.mlp[-1].weight.zero_()
        net.mlp[-1].bias.zero_()
        net.out_mean.zero_()
    return NeuralModel.from_network(net)


def test_a_residual_model_with_a_silent_network_is_the_rigid_body() -> None:
    # The project's one dynamics function, aerodynamics off, on the Hummingbird (its own mixer and inertia).
    params = load_vehicle("hummingbird").to_quad_params().aero_off
    model = _silent_residual_model()
    xs, us = random_states(20)
    want = state_derivative(xs, us, params)
    np.testing.assert_allclose(model.f(xs, us), want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # and the normalisation's targets of rigid-body data are zero: nothing left for the network to learn
    features, targets = network_pairs(model.config, xs, us, want)
    assert features.shape == (20, 10) and targets.shape == (20, 6)
    assert np.abs(targets).max() < 1e-11 * np.abs(want).max()
    np.testing.assert_allclose(features[:, 3:], np.concatenate([xs[:, 9:12], us], 1), rtol=0, atol=0)


def test_the_residual_acts_in_the_body_frame() -> None:
    # Turning the vehicle and its velocity by the same yaw turns v_dot with them and leaves omega_dot alone:
    # the network only sees the body-frame velocity, the rates and the inputs.
    model = NeuralModel.from_network(random_network("residual"))
    xs, us = random_states(8)
    yaw = 0.7
    c, s_ = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    turned = xs.copy()
    turned[:, 5] += yaw
    turned[:, 6:9] = xs[:, 6:9] @ rz.T
    f0, f1 = model.f(xs, us), model.f(turned, us)
    np.testing.assert_allclose(f1[:, 6:9], f0[:, 6:9] @ rz.T, rtol=0, atol=1e-12 * np.abs(f0).max())
    np.testing.assert_allclose(f1[:, 9:12], f0[:, 9:12], rtol=0, atol=1e-12 * np.abs(f0).max())
    # the graybox network sees the attitude itself: the same turn changes what it predicts
    gray = NeuralModel.from_network(random_network("graybox"))
    g0, g1 = gray.f(xs, us), gray.f(turned, us)
    assert np.abs(g1[:, 6:9] - g0[:, 6:9] @ rz.T).max() > 1e-3


def test_the_residual_structure_needs_its_rigid_body_and_refuses_the_second_order_pass() -> None:
    with pytest.raises(ConfigError, match=r"residual.*needs the vehicle's rigid body"):
        ModelConfig("residual")
    with pytest.raises(ConfigError, match=r"graybox.*takes no rigid body"):
        ModelConfig("graybox", rigid_body=RIGID)
    bad = (*RIGID.inertia[:4], -1.0, *RIGID.inertia[5:])
    with pytest.raises(ConfigError, match=r"inertia must be symmetric positive definite"):
        RigidBody(RIGID.mass, RIGID.gravity, bad, RIGID.mixer)
    with pytest.raises(ConfigError, match=r"mass .* must be > 0"):
        RigidBody(0.0, RIGID.gravity, RIGID.inertia, RIGID.mixer)
    model = NeuralModel.from_network(random_network("residual"))
    xs, us = random_states(2)
    with pytest.raises(ConfigError, match=r"residual structure has no second-order pass"):
        model.f_and_tangents(np.concatenate([xs, us], 1))
    from nnmpc_controller.controllers.nmpc import make_nmpc_node

    params = load_vehicle("hummingbird").to_quad_params()
    with pytest.raises(ConfigError, match=r"nmpc-node: model .* residual structure"):
        make_nmpc_node(params, 0.01, model)


def test_a_residual_artifact_round_trips_with_its_rigid_body(tmp_path) -> None:
    path, net = saved(tmp_path, "residual")
    loaded = load_artifact(path)
    assert loaded.model.config.rigid_body == RIGID and loaded.model_id.startswith("residual-")
    xs, us = random_states(10)
    assert np.allclose(loaded.model.f(xs, us), NeuralModel.from_network(net).f(xs, us), rtol=0, atol=1e-12)
    meta = json.loads((path / "model.json").read_text())
    assert meta["architecture"]["features"][:3] == ["vx_body", "vy_body", "vz_body"]
    assert meta["architecture"]["rigid_body"]["mass"] == RIGID.mass
    assert (
        "rigid_body" not in json.loads((saved(tmp_path / "g", "graybox")[0] / "model.json").read_text())["architecture"]
    )
    _edit_arch(path, features=list(range(3, 12)))
    with pytest.raises(ModelArtifactError, match=r"features .* are not this code's"):
        load_artifact(path)


def _body_drag_flights(n_flights: int, drag: np.ndarray, n: int = 150, dt: float = 0.02) -> list:
    """The Hummingbird's rigid body with a body-frame linear drag a = -drag * (R^T v), flown open loop on
    dithered hover inputs from random velocities (RK4, 10 steps a tick): what the residual structure can
    represent exactly."""
    from quad_common.kinematics import rotation

    vehicle = load_vehicle("hummingbird")
    params = vehicle.to_quad_params().aero_off
    meta = {"vehicle": "hummingbird", "vehicle_name": "hummingbird", "vehicle_hash": vehicle.content_hash()}

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = state_derivative(x, u, params)
        r = rotation(np, x[3:6])
        out[6:9] += r @ (-drag * (r.T @ x[6:9]))
        return out

    rng = np.random.default_rng(21)
    flights = []
    for i in range(n_flights):
        x = np.zeros(12)
        x[2], x[3:6], x[6:9] = 20.0, rng.normal(0, 0.1, 3), rng.uniform(-4, 4, 3)
        xs, us = [], []
        for _ in range(n):
            u = np.array(params.hover_u) * (1.0 + rng.normal(0, 0.03, 4))
            xs.append(x.copy())
            us.append(u)
            h = dt / 10
            for _ in range(10):
                k1 = f(x, u)
                k2 = f(x + h / 2 * k1, u)
                k3 = f(x + h / 2 * k2, u)
                k4 = f(x + h * k3, u)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        flights.append(Flight(np.arange(n) * dt, np.array(xs), np.array(us), name=f"drag{i}", meta=meta))
    return flights


def test_the_residual_structure_learns_a_body_frame_drag() -> None:
    """Flights of the rigid body plus a known body-frame drag: the trained residual model has the flights'
    vehicle's rigid body (from their metadata), and on the flight it did not train on, its acceleration beyond
    the rigid body's is that drag."""
    from quad_common.kinematics import rotation

    drag = np.array([0.6, 0.9, 0.3])
    flights = _body_drag_flights(5, drag)
    cfg = _small_config("residual", warm_start_steps=1500, max_minutes=0.4, max_epochs=30)
    res = train(flights[:4], flights[4:], cfg, progress=False)
    model = NeuralModel.from_network(res.net)
    assert model.config.rigid_body == RIGID
    xs, us = flights[4].states, flights[4].commands
    r = rotation(np, xs[:, 3:6])
    want = np.einsum("nij,nj->ni", r, -drag * np.einsum("nji,nj->ni", r, xs[:, 6:9]))
    params = load_vehicle("hummingbird").to_quad_params().aero_off
    got = model.f(xs, us)[:, 6:9] - state_derivative(xs, us, params)[:, 6:9]
    # Tolerance: a quarter of the drag's rms for a small net trained for under half a minute (measured: 11 %;
    # a model that learned no drag is off by 100 %)
    assert np.sqrt(np.mean((got - want) ** 2)) < 0.25 * np.sqrt(np.mean(want**2))
