"""
The paper's controller on the two-link arm (Fig. 4, short horizon)
==================================================================

The adaptive fuzzy computed-torque controller of the paper (256 rules, Sec. 6 gains,
dead-zone, projection and the symmetric law) tracks the desired trajectory of Sec. 6 on the
"true" arm, starting from ``q(0) = (−1.5, −1.2)`` with its consequents fitted to the *nominal*
model by least squares (eq. 28). This is Fig. 4 of the paper for both attenuation levels
ρ, at a short horizon: **2 periods (16 s) here**, where ``python -m train`` runs the paper's
10 (80 s).

ρ = 0.01 lies below the feasibility bound γ* of the Riccati-like equation (18), so it runs
at ``1.05 γ*`` (:func:`neurofuzzy.resolve_rho`; paper notes §3).

Run: ``python examples/paper_controller.py`` (quick settings: 2 periods, one robot per ρ).
"""
import matplotlib.pyplot as plt
import torch

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, TwoLinkArm, resolve_rho, simulate

PERIODS = 2
dt = torch.float64
traj = PaperTrajectory(dtype=dt)
true_arm, nominal_arm = TwoLinkArm.paper_true(dtype=dt), TwoLinkArm.paper_nominal(dtype=dt)

# %%
# One controller per ρ, side by side in one batch: ``batch_shape=(2,)`` gives every element its
# own θ, P and law state, and ``rho`` takes one value per element.
rhos = [resolve_rho(r, 100.0, 65.0, 10.0, infeasible="nearest") for r in (0.01, 0.5)]  # Sec. 6: k_p, k_v, Q
ctrl = AdaptiveFuzzyController(2, batch_shape=(2,), rho=torch.tensor(rhos, dtype=dt), dtype=dt)
ctrl.initialize_least_squares_(nominal_arm, traj, period=traj.period)
print("ρ used per element:", [f"{r:.4g}" for r in rhos])

q0 = torch.tensor([[-1.5, -1.2]], dtype=dt).expand(2, 2).contiguous()  # (B, n)
res = simulate(true_arm, ctrl, traj, q0, torch.zeros_like(q0), t_end=PERIODS * traj.period, record_every=10)
print(f"{res.n_steps} control steps; diverged: {res.diverged.tolist()}")

# %%
# The joint angles against the reference (the first element, ρ = 0.01 run at 1.05 γ*), and the
# tracking error of both elements: the error shrinks within the first period, as in Fig. 4.
t = res.t.numpy()
fig, axes = plt.subplots(2, 2, figsize=(9, 5), sharex=True)
for j in range(2):
    axes[0, j].plot(t, res.q_ref[:, 0, j], "k--", label="reference")
    axes[0, j].plot(t, res.q[:, 0, j], label="q")
    axes[0, j].set_title(f"joint {j + 1}")
    for b, name in enumerate(("ρ = 0.01 (1.05 γ*)", "ρ = 0.5")):
        axes[1, j].plot(t, res.e[:, b, j], label=name)
    axes[1, j].set_xlabel("t (s)")
axes[0, 0].set_ylabel("q (rad)")
axes[1, 0].set_ylabel("e = q − q_d (rad)")
axes[0, 0].legend()
axes[1, 0].legend()
fig.tight_layout()
plt.show()
