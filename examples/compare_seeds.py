"""
Comparing controllers over seeds, with intervals
================================================

A single run says little about a controller with random initial parameters on an uncertain
robot. Here every *seed* is one robot of the Monte Carlo set-up (every mass and rotor inertia
×U(0.8, 1.2), the paper's disturbance) with its own random ``c_u(0)`` for the fuzzy
controller. The adaptive controller, its no-learning ablation and two baselines run on the
same robots, and each is summarised by the **median over the seeds and a 95 % interval of the
median** (order statistics, :func:`neurofuzzy.experiments.intervals.median_interval`), the
cells of the results tables of ``python -m eval``.

Quick settings here: **12 seeds, 2 periods (16 s)**; the ``montecarlo`` scenario of
``python -m eval`` runs 1000 seeds for 3 periods.
"""
import matplotlib.pyplot as plt

from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.experiments.intervals import median_interval
from neurofuzzy.sim.metrics import last_period_rms

SEEDS, PERIODS = 12, 2.0
cfg = ex.scenario_config("montecarlo", {"batch": SEEDS, "periods": PERIODS, "record_every": 10})
setup = ex.build_setup(cfg)           # SEEDS sampled robots, one per seed (seeds_of(cfg))
print("seeds:", ex.seeds_of(cfg))

# %%
# Every controller runs on the same SEEDS robots: the fuzzy variants side by side in one batch
# (``SEEDS`` elements each), the baselines side by side in a ``ControllerBank``.
variants = ex.paper_variants(cfg, ablation=True)
fuzzy = ex.build_fuzzy(setup, variants)
bank = ex.build_baselines(setup, names=("pd", "ct_nominal"))
runs = {"fuzzy": (ex.run(setup, fuzzy, B=len(variants) * SEEDS), [v.label for v in variants]),
        "baselines": (ex.run(setup, bank, B=2 * SEEDS), list(bank.labels))}

rms = {}  # controller -> (SEEDS, n): RMS error of each seed over the last period
for res, labels in runs.values():
    last = last_period_rms(res.e, res.t, setup.trajectory.period)
    for k, label in enumerate(labels):
        rms[label] = last[k * SEEDS:(k + 1) * SEEDS]

# %%
# The median and its interval, per controller and joint.
print(f"{'controller':34s} joint  median [95 % interval of the median] (rad)")
for label, values in rms.items():
    for j in range(values.shape[1]):
        iv = median_interval(values[:, j])
        print(f"{label:34s} {j + 1:5d}  {iv.median:.3e} [{iv.lo:.3e}, {iv.hi:.3e}]")

# %%
# Every seed as a dot, the median as a bar and its interval as a line: where two intervals do
# not overlap, the medians differ beyond what these seeds can tell apart.
fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
for j, ax in enumerate(axes):
    for i, (label, values) in enumerate(rms.items()):
        iv = median_interval(values[:, j])
        ax.plot([i] * SEEDS, values[:, j], "o", alpha=0.4, color=f"C{i}")
        ax.errorbar(i, iv.median, yerr=[[iv.median - iv.lo], [iv.hi - iv.median]], fmt="_", ms=20,
                    capsize=6, color="k")
    ax.set_xticks(range(len(rms)), list(rms), rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_title(f"joint {j + 1}: RMS e over the last period")
axes[0].set_ylabel("rad")
fig.tight_layout()
plt.show()
