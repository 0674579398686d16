"""
Reading the rules and membership plots of a trained model
=========================================================

A fuzzy model is worth its rules only if one can read them. This example trains a small
first-order TSK model on a function of two inputs whose shape is known, then reads it three
ways:

- :func:`~neurofuzzy.fuzzy.tsk.plot_memberships`: each input's labels after training. Where
  labels overlap, rules share credit; a label that drifted off the data covers nothing.
- :func:`~neurofuzzy.fuzzy.tsk.rules_as_text`: one line per rule, in the inputs' own units
  (the model's standardisation folded in): "IF x1 is A1 AND x2 is A2 THEN y1 = …" with the
  rule's local linear model (``units="standardised"`` writes it on the axis ``z`` the labels
  live on).
- :func:`~neurofuzzy.fuzzy.tsk.plot_surface`: the model's output over the two inputs, to hold
  against the target.

Quick settings here: a 3 × 3 grid of Gaussian labels (9 rules), 60 epochs of hybrid learning.
"""
import math

import matplotlib.pyplot as plt
import torch

from neurofuzzy.fuzzy.tsk import fit_hybrid, plot_memberships, plot_surface, rmse, rules_as_text, tsk_from_data

gen = torch.Generator().manual_seed(0)
x = (torch.rand(600, 2, generator=gen, dtype=torch.float64) * 2 - 1) * math.pi   # (N, d)
y = torch.sin(x[:, 0]) + 0.5 * x[:, 1]                                               # (N,)
model = tsk_from_data(x, y, rules="grid", num_labels=3, membership="gaussian")
fit_hybrid(model, x, y, epochs=60, lr=0.01)
print(f"{model.num_rules} rules, training RMSE {float(rmse(model, x, y)):.4f}")

# %%
# The rules. ``y = sin(x1) + x2/2`` is linear in x2 everywhere, so every rule's coefficient of
# x2 is about the same, while the coefficient of x1 changes sign from the middle label of x1 to
# the outer ones, where sin bends.
print("\n".join(rules_as_text(model, digits=3)))

# %%
# The labels of each input after training, on each input's own axis.
plot_memberships(model, input_names=["x1", "x2"])
plt.show()

# %%
# The learned surface over the two inputs.
plot_surface(model, inputs=(0, 1))
plt.show()
