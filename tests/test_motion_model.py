"""The PPCA motion model, its interpolation, its files, and its Drake system."""

from pathlib import Path

import numpy as np
import pytest

from ramo_drake.config.errors import RamoInputError
from ramo_drake.learning.demonstrations import load_demonstrations, resample
from ramo_drake.learning.model_plot import plot_motion_model
from ramo_drake.learning.motion_model import MotionModel

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "models" / "demos"


def _shipped(kind: str) -> list:
    return load_demonstrations(sorted((SHIPPED / kind).glob("*.csv")))


@pytest.fixture(scope="module")
def approach_demos():
    return _shipped("approach")


@pytest.fixture(scope="module")
def model(approach_demos):
    return MotionModel.fit(approach_demos, kind="approach")


def _low_rank_data(rng, N, M, k, sigma):
    """N arrays [t, x, y, z] drawn from y = W chi + b + sigma * eps, with the true W."""
    s = np.linspace(0.0, 1.0, M)
    b = np.column_stack([s, np.sin(3 * s), s**2]).ravel()
    W = np.linalg.qr(rng.standard_normal((3 * M, k)))[0] * np.array([3.0, 2.0, 1.0])[:k]
    Y = rng.standard_normal((N, k)) @ W.T + b + sigma * rng.standard_normal((N, 3 * M))
    return [np.column_stack([s, y.reshape(M, 3)]) for y in Y], W


def test_fit_recovers_a_known_low_rank_model():
    rng = np.random.default_rng(42)
    N, M, k, sigma = 200, 50, 3, 0.05
    demos, W_true = _low_rank_data(rng, N, M, k, sigma)
    fitted = MotionModel.fit(demos, n_components=k, n_samples=M)
    U_true = np.linalg.qr(W_true)[0]
    U_fit = np.linalg.qr(fitted.basis_samples.reshape(3 * M, k))[0]
    cosines = np.linalg.svd(U_true.T @ U_fit, compute_uv=False)
    worst_angle = np.arccos(np.clip(cosines.min(), -1.0, 1.0))
    # Perturbation theory: sin(angle) ~ sigma * sqrt(D / N) / (smallest signal std), ~0.04.
    print(f"\nPPCA recovery: worst principal angle {worst_angle:.4f} rad, "
          f"sigma^2 fit {fitted.noise_variance:.6f} vs true {sigma**2:.6f}")
    assert worst_angle < 0.1
    assert fitted.noise_variance == pytest.approx(sigma**2, rel=0.1)
    # Component variances are lambda_j - sigma^2; the true ones are 9, 4, 1.
    np.testing.assert_allclose(fitted.component_variances, [9.0, 4.0, 1.0], rtol=0.3)
    np.testing.assert_allclose(fitted.component_variances + fitted.noise_variance,
                               fitted.eigenvalues[:k], rtol=1e-12)
    # Left to choose, 3 components reach the variance target; 2 do not.
    # (signal 9 + 4 + 1 of a total 14 + D sigma^2 = 14.375: 97.4% and 90.4%)
    assert MotionModel.fit(demos, explained_variance=0.95, n_samples=M).n_components == 3
    assert MotionModel.fit(demos, explained_variance=0.85, n_samples=M).n_components == 2


def test_fit_refuses_bad_arguments(approach_demos):
    two = approach_demos[:2]
    with pytest.raises(RamoInputError, match="need at least 2"):
        MotionModel.fit(approach_demos[:1])
    with pytest.raises(RamoInputError, match=r"less than the number of demonstrations \(2\), got 2"):
        MotionModel.fit(two, n_components=2)
    with pytest.raises(RamoInputError, match="n_components: must be at least 1"):
        MotionModel.fit(two, n_components=0)
    for bad in (0.0, 1.5):
        with pytest.raises(RamoInputError, match=r"explained_variance: must be in \(0, 1\]"):
            MotionModel.fit(two, explained_variance=bad)
    with pytest.raises(RamoInputError, match=r"demonstration 1: expected a Demonstration or an array"):
        MotionModel.fit([approach_demos[0], np.zeros((4, 3))])
    same = [approach_demos[0]] * 3
    with pytest.raises(RamoInputError, match="all are identical"):
        MotionModel.fit(same)
    assert MotionModel.fit(two).noise_variance > 0  # rank-deficient: floored, still proper


def test_training_demos_are_reconstructed_within_the_noise(model, approach_demos):
    sigma2 = model.noise_variance
    per_demo = []
    for demo in approach_demos:
        residual = model.evaluate(model.sample_points, model.project(demo)) - resample(demo)
        per_demo.append(np.mean(residual**2))
    print(f"\nreconstruction: k={model.n_components}, sigma={1e3 * np.sqrt(sigma2):.1f} mm, "
          f"mean sq residual/sigma^2 {np.mean(per_demo) / sigma2:.3f}, worst {max(per_demo) / sigma2:.3f}")
    # Over the training set the discarded eigenvalues are exactly the residual energy:
    # mean residual per coordinate = (D - k)/D sigma^2 (+ the posterior's small shrinkage).
    assert np.mean(per_demo) <= 1.02 * sigma2
    assert max(per_demo) <= 4.0 * sigma2
    # Whereas the mean trajectory alone is far off.
    assert np.mean([np.mean((model.mean_samples - resample(d)) ** 2) for d in approach_demos]) > 20 * sigma2


@pytest.mark.parametrize("kind, s_known, bound", [("approach", 1.0, 0.3), ("depart", 0.0, 0.6)])
def test_leave_one_corner_out_prediction_from_the_endpoint(kind, s_known, bound):
    """Predict each corner's demos from their corner point alone, with a model that
    never saw that corner. Departs are pinned at their start (s = 0), approaches at
    their end; departs carry more endpoint-independent variation (via point, timing)."""
    demos = _shipped(kind)
    corner = np.array([int(d.source.rsplit("_c", 1)[1].split("_")[0]) for d in demos])
    Y = np.stack([resample(d) for d in demos])
    spread = np.linalg.norm(Y - Y.mean(axis=0), axis=2).mean()
    errors, mean_errors = [], []
    for c in range(8):
        held_out = corner == c
        fitted = MotionModel.fit([d for d, h in zip(demos, held_out) if not h])
        for y in Y[held_out]:
            chi = fitted.condition_on_endpoint(y[-1] if s_known == 1.0 else y[0], s=s_known)
            errors.append(np.linalg.norm(fitted.evaluate(fitted.sample_points, chi) - y, axis=1).mean())
            mean_errors.append(np.linalg.norm(fitted.mean_samples - y, axis=1).mean())
    error = float(np.mean(errors))
    print(f"\nLOO {kind}: mean error {1e3 * error:.1f} mm (worst {1e3 * max(errors):.1f}), "
          f"unconditioned mean trajectory {1e3 * np.mean(mean_errors):.1f} mm, "
          f"spread of demos {1e3 * spread:.1f} mm, ratio {error / spread:.3f}")
    assert error < bound * spread
    assert error < 0.5 * np.mean(mean_errors)


def test_condition_on_endpoint_reaches_the_endpoint(model):
    target = model.mean(1.0) + np.array([0.03, -0.02, 0.02])
    chi = model.condition_on_endpoint(target)
    assert np.linalg.norm(model.evaluate(1.0, chi) - target) < 0.005
    s, points = np.array([0.0, 1.0]), np.vstack([model.mean(0.0), target])
    np.testing.assert_allclose(model.condition_on_points(s, points),
                               model.condition_on_points(1.0, target), atol=0.05)
    with pytest.raises(RamoInputError, match="p_W: expected 1 point"):
        model.condition_on_endpoint(np.zeros(2))


def test_interpolation_is_exact_at_samples_and_c1(model):
    rng = np.random.default_rng(0)
    chi = rng.standard_normal(model.n_components)
    knots = model.sample_points
    np.testing.assert_allclose(model.evaluate(knots, chi),
                               model.basis_samples @ chi + model.mean_samples, atol=1e-14)
    # d/ds against central differences away from knots.
    s = rng.uniform(0.01, 0.99, 50)
    h = 1e-6
    np.testing.assert_allclose(model.derivative(s, chi),
                               (model.evaluate(s + h, chi) - model.evaluate(s - h, chi)) / (2 * h),
                               atol=1e-6)
    np.testing.assert_allclose(model.basis_derivative(s),
                               (model.basis(s + h) - model.basis(s - h)) / (2 * h), atol=1e-6)
    # C1: the slope just left and just right of every inner knot agree.
    inner = knots[1:-1]
    eps = 1e-9
    jump = model.derivative(inner + eps, chi) - model.derivative(inner - eps, chi)
    slope_change = np.abs(np.diff(model.derivative(knots, chi), axis=0)).max()
    assert np.abs(jump).max() < 1e-5 * slope_change
    # A piecewise-linear interpolant would have slope jumps of this size.
    assert slope_change > 1e-2


def test_scalar_and_array_s_and_range(model):
    chi = np.ones(model.n_components)
    k = model.n_components
    assert model.evaluate(0.3, chi).shape == (3,)
    assert model.derivative(0.3, chi).shape == (3,)
    assert model.mean(0.3).shape == (3,)
    assert model.basis(0.3).shape == (3, k)
    assert model.basis_derivative(0.3).shape == (3, k)
    s = np.array([0.0, 0.3, 1.0])
    assert model.evaluate(s, chi).shape == (3, 3) and model.basis(s).shape == (3, 3, k)
    np.testing.assert_array_equal(model.evaluate(s, chi)[1], model.evaluate(0.3, chi))
    f, df, W = model.evaluate_all(s, chi)
    np.testing.assert_allclose(f, model.basis(s) @ chi + model.mean(s), atol=1e-15)
    np.testing.assert_array_equal(df, model.derivative(s, chi))
    np.testing.assert_array_equal(W, model.basis(s))
    np.testing.assert_allclose(model.evaluate(1.0 + 1e-10, chi), model.evaluate(1.0, chi), atol=1e-9)
    for bad in (-1e-6, 1.01, np.nan, [0.2, 2.0]):
        with pytest.raises(RamoInputError, match=r"s: must lie in \[0, 1\]"):
            model.evaluate(bad, chi)
    with pytest.raises(RamoInputError, match=f"chi: expected {k} latent values, got 2"):
        model.evaluate(0.5, np.zeros(2))


def test_log_likelihood_matches_dense_gaussian_and_ranks_demos():
    rng = np.random.default_rng(1)
    demos, _ = _low_rank_data(rng, 30, 8, 2, 0.1)
    small = MotionModel.fit(demos, n_components=2, n_samples=8)
    W, b = small.basis_samples.reshape(24, 2), small.mean_samples.ravel()
    C = W @ W.T + small.noise_variance * np.eye(24)
    d = demos[0][:, 1:].ravel() - b
    dense = -0.5 * (24 * np.log(2 * np.pi) + np.linalg.slogdet(C)[1] + d @ np.linalg.solve(C, d))
    assert small.log_likelihood(demos[0]) == pytest.approx(dense, rel=1e-10)
    shifted = demos[0].copy()
    shifted[:, 1:] += 0.5
    assert small.log_likelihood(shifted) < small.log_likelihood(demos[0]) - 10
    np.testing.assert_allclose(small.project(demos[0]),
                               np.linalg.solve(W.T @ W + small.noise_variance * np.eye(2), W.T @ d))


def test_samples_are_distributed_as_the_model(model):
    rng = np.random.default_rng(3)
    samples = np.stack([model.sample(rng) for _ in range(2000)])
    assert samples.shape[1:] == (model.n_samples, 3)
    np.testing.assert_allclose(samples.mean(axis=0), model.mean_samples, atol=0.01)
    flat = samples.reshape(2000, -1) - model.mean_samples.ravel()
    W = model.basis_samples.reshape(-1, model.n_components)
    np.testing.assert_allclose(np.linalg.lstsq(W, flat.T, rcond=None)[0].std(axis=1), 1.0, atol=0.05)
    noisy = model.sample(rng, with_noise=True) - model.mean_samples
    assert noisy.std() > 0


def test_save_load_round_trips_exactly(model, tmp_path):
    path = model.save(tmp_path / "m.npz")
    back = MotionModel.load(path)
    for name in ("mean_samples", "basis_samples", "eigenvalues"):
        assert np.array_equal(getattr(back, name), getattr(model, name))
    assert back.noise_variance == model.noise_variance
    assert (back.kind, back.resample_by, back.n_demonstrations) == ("approach", "time", 16)
    s, chi = np.linspace(0, 1, 33), np.arange(model.n_components, dtype=float)
    assert np.array_equal(back.evaluate_all(s, chi)[0], model.evaluate_all(s, chi)[0])
    with pytest.raises(RamoInputError, match=r"m\.npz: exists already"):
        model.save(path)
    model.save(path, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def _npz_with(path, model, **changes):
    arrays = {
        "format_version": np.array(1), "kind": np.array("approach"), "resample_by": np.array("time"),
        "n_demonstrations": np.array(16), "mean": model.mean_samples.ravel(),
        "W": model.basis_samples.reshape(-1, model.n_components),
        "noise_variance": np.array(model.noise_variance), "eigenvalues": model.eigenvalues,
    }
    arrays.update(changes)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def test_load_refuses_bad_files(model, tmp_path):
    cases = {
        "missing.npz": (None, r"missing\.npz: motion model file not found"),
        "text.npz": ("text", r"text\.npz: not a readable motion model NPZ"),
        "version.npz": ({"format_version": np.array(2)}, r"version\.npz: motion model format_version 2"),
        "no_W.npz": ({"W": None}, r"no_W\.npz: not a motion model: missing W"),
        "shape.npz": ({"W": np.zeros((5, 2))}, r"shape\.npz: motion model arrays have wrong shapes"),
        "nan.npz": ({"noise_variance": np.array(np.nan)}, r"nan\.npz: motion model has non-finite"),
    }
    for name, (setup, message) in cases.items():
        path = tmp_path / name
        if setup == "text":
            path.write_text("hello")
        elif setup is not None:
            _npz_with(path, model, **setup)
        with pytest.raises(RamoInputError, match=message):
            MotionModel.load(path)


def test_shipped_models_are_loadable_and_fit_their_demos():
    for kind in ("approach", "depart"):
        shipped = MotionModel.load(REPO / "models" / f"{kind}_model.npz")
        refit = MotionModel.fit(_shipped(kind), kind=kind)
        assert shipped.kind == kind and shipped.n_components >= 3
        assert np.array_equal(shipped.mean_samples, refit.mean_samples)
        assert shipped.noise_variance == pytest.approx(refit.noise_variance, rel=1e-12)


def test_plot_writes_a_png_and_refuses_to_clobber(tmp_path):
    rng = np.random.default_rng(5)
    small = MotionModel.fit(_low_rank_data(rng, 10, 20, 2, 0.01)[0], n_components=2, n_samples=20)
    path = plot_motion_model(small, tmp_path / "m.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(RamoInputError, match=r"m\.png: exists already"):
        plot_motion_model(small, path)
