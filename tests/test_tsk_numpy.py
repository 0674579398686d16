"""The low-level TSK takes NumPy input (converted once to the model's dtype) and has a predict."""
import numpy as np
import pytest
import torch

import neurofuzzy
from neurofuzzy.datasets import sinc
from neurofuzzy.fuzzy.tsk import fit_adam, fit_hybrid, least_squares_, rmse, tsk_from_data


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_numpy_and_tensor_input_give_the_same_model_and_fit(seed):
    """tsk_from_data, fit_hybrid, rmse and the forward take NumPy arrays and give bitwise the fit of the tensors."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (60, 2))
    y = np.sin(3 * X[:, 0]) * X[:, 1]
    a = tsk_from_data(X, y, num_labels=3)
    b = tsk_from_data(torch.from_numpy(X), torch.from_numpy(y), num_labels=3)
    fit_hybrid(a, X, y, epochs=3, x_val=X[:10], y_val=y[:10])
    fit_hybrid(b, torch.from_numpy(X), torch.from_numpy(y), epochs=3)
    assert torch.equal(a(X), b(torch.from_numpy(X)))
    assert torch.equal(rmse(a, X, y), rmse(b, torch.from_numpy(X), torch.from_numpy(y)))


def test_the_dtype_rule():
    """NumPy float32 builds a float32 model, other NumPy dtypes float64; a model converts NumPy input of any
    dtype to its own (float32 data into a float64 model is computed in float64)."""
    X = np.arange(40, dtype=np.int64).reshape(20, 2)
    m = tsk_from_data(X, X.sum(1), num_labels=2)
    assert m.consequent.theta.dtype == torch.float64
    assert tsk_from_data(X.astype(np.float32), X.sum(1), num_labels=2).consequent.theta.dtype == torch.float32
    least_squares_(m, X, X.sum(1))
    assert m(X.astype(np.float32)).dtype == torch.float64
    with pytest.raises(neurofuzzy.ConfigError, match="array of numbers"):
        m([["a", "b"]])


def test_predict_answers_numpy_for_numpy_and_tensors_for_tensors():
    """TSK.predict: no gradient graph, a NumPy array for NumPy (or list) input, a tensor for a tensor;
    the values are the forward's; Adam trains from NumPy too."""
    X, z = sinc()
    m = tsk_from_data(X, z, rules="cluster", num_rules=6)
    fit_adam(m, X, z, epochs=5, lr=0.05, batch_size=32)
    p = m.predict(X)
    assert isinstance(p, np.ndarray) and p.shape == (121, 1)
    t = m.predict(torch.from_numpy(X))
    assert isinstance(t, torch.Tensor) and not t.requires_grad
    assert np.array_equal(p, t.numpy()) and np.array_equal(m.predict(X.tolist()), p)
