"""
ANFIS on the Mackey-Glass series
================================

Jang's benchmark of 1993: predict ``x(t + 6)`` of the Mackey-Glass delay equation
``dx/dt = 0.2 x(t−τ) / (1 + x(t−τ)^10) − 0.1 x(t)`` (τ = 17) from ``x(t−18), x(t−12), x(t−6),
x(t)``, with 16 rules (2 generalised-bell labels on each of the 4 inputs), first-order
consequents and hybrid learning (least squares for the consequents, a gradient step for the
premises), 500 training and 500 checking pairs.

The series comes from :func:`neurofuzzy.datasets.mackey_glass`, which integrates the equation by
RK4 of step 0.1 the way Jang's own program does (``delay="held"``: the delayed value read from a
ring of past values and held over the four stages of a step; its docstring has the details, and
``delay="interpolated"`` gives the other scheme); :func:`neurofuzzy.datasets.mackey_glass_benchmark`
makes Jang's training and checking pairs from it.

Quick settings here: **100 epochs** of Jang's premise step (the benchmark runs 500, where the
checking RMSE reaches about 0.0011; Jang published 0.0015).
"""
import matplotlib.pyplot as plt
import torch

from neurofuzzy.datasets import mackey_glass, mackey_glass_benchmark
from neurofuzzy.fuzzy.tsk import fit_hybrid, rmse, tsk_from_data

torch.set_num_threads(1)  # tensors this small: torch's thread pool costs more than it saves
EPOCHS = 100
x_train, y_train, x_check, y_check = (torch.from_numpy(a) for a in mackey_glass_benchmark(delay="held"))
# (500, 4), (500,) each, float64
model = tsk_from_data(x_train, y_train, rules="grid", num_labels=2, membership="generalized_bell", firing="linear")
history = fit_hybrid(model, x_train, y_train, epochs=EPOCHS, lr=0.01, premise="jang", x_val=x_check, y_val=y_check)
print(f"{model.num_rules} rules; after {EPOCHS} epochs: training RMSE {float(rmse(model, x_train, y_train)):.5f}, "
      f"checking RMSE {float(rmse(model, x_check, y_check)):.5f}")

# %%
# The series, the prediction on the checking half, and the learning curves.
series = mackey_glass(1200)
pred = model(x_check).detach()
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
axes[0].plot(range(len(series)), series, lw=0.8, label="x(t)")
axes[0].plot(range(624, 1124), pred, "--", lw=0.8, label="ANFIS, checking pairs")
axes[0].set_xlabel("t")
axes[0].legend()
axes[1].semilogy(history.stacked("train_rmse"), label="training")
axes[1].semilogy(history.stacked("val_rmse"), label="checking")
axes[1].set_xlabel("epoch")
axes[1].set_ylabel("RMSE")
axes[1].legend()
fig.tight_layout()
plt.show()
