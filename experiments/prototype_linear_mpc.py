"""PROTOTYPE, not part of the product (issue 5 will replace it): a single full-state linear MPC on a model.

Each tick: linearise the model about the current state and the last input,
discretise (ZOH, affine term kept), hold that model over the horizon, build
the condensed QP of eqs. (18)-(22) with the paper's Q and R, solve with OSQP,
apply the first increment. No cascade, no fallback ladder, no node: it only
answers "does the shipped neural ODE support a linearised MPC?" (in process).

    python experiments/prototype_linear_mpc.py nn|true|nominal rd1|rd2|rd3|hover [N Nu Q du_max]

Measured 2026-12-13 on the 2-core machine with the shipped default model,
N = 20, Nu = 5, du_max = 3, while a model trained in the background
(RMSE after 5 s): rd1 nn 0.087 / true 0.073 / nominal 0.399 m; rd2 nn 0.095 /
true 0.073 / nominal 0.398 m; hover nn 0.009 m; rd3 fails for all three (beyond
authority at full speed, DESIGN.md §3). Tick p50 10-17 ms, p99 31-50 ms.
"""
import json, sys, time
import numpy as np
from quad_sim import QuadParams, Simulator, SimConfig
from traj_gen import make_trajectory
from nnmpc_controller.artifact import load_artifact
from nnmpc_controller.dynamics_models import PhysicsModel
from nnmpc_controller.linearise import linearise, DiscreteAffine
from nnmpc_controller.condensed_qp import CondensedQP, prediction_matrices
from nnmpc_controller.harness import horizon_from_trajectory
p = QuadParams()
which, trajname = sys.argv[1], sys.argv[2]
N, NU = (int(sys.argv[3]), int(sys.argv[4])) if len(sys.argv) > 4 else (20, 5)
model = load_artifact().model if which == "nn" else PhysicsModel(p if which == "true" else p.aero_off)
qdiag = np.array([1.5, 5, 5, 1, 1, 1, 0, 0, 0, 0, 0, 0]) if len(sys.argv) < 6 else np.array(json.loads(sys.argv[5]))
traj = make_trajectory(trajname)
sim = Simulator(p, SimConfig(), state=traj.start_state())
C = np.eye(12)
qp = CondensedQP(N * 12, NU, 4, np.tile(qdiag, N), np.full(NU * 4, 0.1))
u_prev = np.full(4, p.hover_input)
errs, times, fails = [], [], 0
for k in range(300):
    x = sim.measure()
    ref = horizon_from_trajectory(traj, k * 0.1, N + 1, 0.1)
    t0 = time.perf_counter()
    d = linearise(model, x, u_prev, 0.1)
    dyn = DiscreteAffine(np.repeat(d.ad[None], N, 0), np.repeat(d.bd[None], N, 0), np.repeat(d.cd[None], N, 0))
    y0, M = prediction_matrices(dyn, x, u_prev, C, NU)
    r = np.zeros((N, 12)); r[:, 0:3] = ref.position[1:]; r[:, 5] = ref.yaw[1:]; r[:, 6:9] = ref.velocity[1:]
    res = qp.solve(M, y0, r.reshape(-1), u_prev, np.zeros(4), np.full(4, 9.0), np.full(4, float(sys.argv[6]) if len(sys.argv)>6 else 3.0))
    times.append(time.perf_counter() - t0)
    if res.ok:
        u = np.clip(u_prev + res.du[0], 0, 9)
    else:
        fails += 1; u = u_prev
    sim.step(u, 0.1); u_prev = u
    errs.append(np.linalg.norm(sim.state[0:3] - traj((k + 1) * 0.1).position))
    if k % 10 == 0 and len(sys.argv) > 7: print(k, np.round(sim.state, 2), np.round(u, 2))
    if not np.all(np.isfinite(sim.state)) or abs(sim.state[3]) > 1.5: print("diverged at", k); break
e = np.array(errs)
print(which, trajname, "rmse after 5s %.3f max %.3f" % (np.sqrt(np.mean(e[50:]**2)), e.max()), "tick p50 %.2f ms p99 %.2f" % (1e3*np.median(times), 1e3*np.percentile(times, 99)), "fails", fails)
