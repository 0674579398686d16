"""
A TSK model in a scikit-learn ``Pipeline`` with ``GridSearchCV``
================================================================

:class:`neurofuzzy.TSKRegressor` is a scikit-learn estimator, so it goes into a ``Pipeline``
behind a scaler and its settings are chosen by cross-validation like any other model's. Here
the grid is the rule count and the premise step of the hybrid method (Adam, or Jang's
original steepest descent), on Friedman #1 with 5 inputs.

Quick settings here: **300 training samples, 15 epochs, 2 folds, a 2 × 2 grid**.
"""
import torch
from sklearn.datasets import make_friedman1
from sklearn.model_selection import GridSearchCV, train_test_split
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from neurofuzzy import TSKRegressor

torch.set_num_threads(1)  # tensors this small: torch's thread pool costs more than it saves
X, y = make_friedman1(450, n_features=5, noise=0.1, random_state=0)
X_train, X_test, y_train, y_test = train_test_split(X, y, test_size=150, random_state=0)

pipe = make_pipeline(StandardScaler(), TSKRegressor(rules="cluster", tnorm="geometric", epochs=15, random_state=0))
grid = GridSearchCV(pipe, {"tskregressor__n_rules": [4, 8], "tskregressor__premise": ["adam", "jang"]},
                    cv=2, scoring="neg_root_mean_squared_error")
grid.fit(X_train, y_train)

# %%
# Every setting's cross-validated RMSE, and the refitted best pipeline on the held-out test set.
for params, score in zip(grid.cv_results_["params"], grid.cv_results_["mean_test_score"]):
    print(f"{params}: cross-validated RMSE {-score:.3f}")
print("best:", grid.best_params_)
print(f"test R² of the best pipeline: {grid.best_estimator_.score(X_test, y_test):.3f}")
