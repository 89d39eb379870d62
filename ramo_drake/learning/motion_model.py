"""The PPCA motion model of the paper's eq. (1): f(s, chi) = W(s) chi + b(s), chi ~ N(0, I).

Each demonstration is resampled to M values of the path variable s in [0, 1] and
flattened to y_i in R^(3M) (sample-major: [x0, y0, z0, x1, ...]). Maximum-likelihood
probabilistic PCA (Tipping & Bishop 1999) in closed form then gives the mean b, the
basis W = U_k (Lambda_k - sigma^2 I)^(1/2) and the isotropic noise variance sigma^2,
the mean of the discarded eigenvalues of the sample covariance
(`ramo_drake.learning.ppca`).

Between the M samples, b(s) and W(s) are interpolated by a cubic Hermite spline with
Catmull-Rom (central finite-difference) tangents, one-sided at the ends: C1 in s and
exact at the samples. The cubic coefficients of b and of every column of W are
precomputed for each interval and stacked together with those of their s-derivatives,
so that evaluating f, df/ds and W at a batch of s values is one compiled pass of
Horner's rule over them (`ramo_drake.learning.spline`) -- cheap enough for the
reactive controller to do each tick at many look-ahead values of s.

The diagram's `ramo_drake.control.trajectory_generator.TrajectoryGenerator` owns the
models and hands them to the reactive controller.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from ramo_drake.config.errors import RamoInputError
from ramo_drake.learning.demonstrations import Demonstration, as_demonstration, resample
from ramo_drake.learning.model_files import read_model_file, write_model_file
from ramo_drake.learning.ppca import check_ppca, ppca
from ramo_drake.learning.spline import hermite_coefficients, spline

S_TOLERANCE = 1e-9  # s this far outside [0, 1] is clipped; further is refused


class MotionModel:
    """A learned distribution of tool-point trajectories f(s, chi) = W(s) chi + b(s).

    Build one with `MotionModel.fit` (from demonstrations) or `MotionModel.load`.
    Instances are immutable.
    """

    def __init__(
        self,
        mean_flat: np.ndarray,
        W_flat: np.ndarray,
        noise_variance: float,
        eigenvalues: np.ndarray,
        kind: str = "",
        resample_by: str = "time",
        n_demonstrations: int = 0,
    ) -> None:
        """Wraps fitted PPCA parameters; prefer `fit` or `load`.

        Args:
            mean_flat: (3M,) mean b at the samples, sample-major.
            W_flat: (3M, k) basis W at the samples, sample-major rows.
            noise_variance: sigma^2 (m^2), > 0.
            eigenvalues: all eigenvalues of the demonstrations' sample covariance
                that the fit computed (descending; at most N of them).
            kind: free label, e.g. "approach" or "depart".
            resample_by: how demonstrations are mapped to s ("time" or "arc_length").
            n_demonstrations: how many demonstrations were fitted (for information).
        """
        self._b = np.array(mean_flat, dtype=np.float64)
        self._W = np.array(W_flat, dtype=np.float64)
        self._sigma2 = float(noise_variance)
        self._eigenvalues = np.array(eigenvalues, dtype=np.float64)
        self._kind = str(kind)
        self._resample_by = str(resample_by)
        self._n_demonstrations = int(n_demonstrations)
        for array in (self._b, self._W, self._eigenvalues):
            array.flags.writeable = False
        M, k = self.n_samples, self.n_components
        # Interval polynomial coefficients of the columns (axis d, j), with j = 0 for b
        # and j = 1..k for W[:, j-1], for the values and for their s-derivatives.
        samples = np.concatenate([self._b.reshape(M, 3, 1), self._W.reshape(M, 3, k)], axis=2)
        value, derivative = hermite_coefficients(samples.reshape(M, -1))
        # (M-1, 2*3*(k+1), 4): per interval, rows (value|d/ds, axis, j), columns u^p.
        self._coefficients = np.ascontiguousarray(
            np.concatenate([value, derivative], axis=2).transpose(0, 2, 1)
        )
        self._no_chi = np.zeros(k)
        # For Woodbury: M_post = W^T W + sigma^2 I, the latent posterior precision * sigma^2.
        self._posterior_precision_chol = np.linalg.cholesky(
            self._W.T @ self._W + self._sigma2 * np.eye(k)
        )

    # ---------------------------------------------------------------- fitting

    @classmethod
    def fit(
        cls,
        demos: Sequence[Demonstration | np.ndarray],
        n_components: int | None = None,
        explained_variance: float = 0.98,
        n_samples: int = 100,
        *,
        by: Literal["time", "arc_length"] = "time",
        kind: str = "",
    ) -> "MotionModel":
        """Maximum-likelihood PPCA of demonstrations, in closed form.

        Args:
            demos: `Demonstration`s or (T, 4) arrays of rows [t, x, y, z].
            n_components: k; if None, the smallest k whose eigenvalues reach
                `explained_variance` of the total (at most N - 1).
            explained_variance: in (0, 1]; used only when n_components is None. The
                default 0.98 keeps the bottom/top (z) component of the shipped approach
                set, which at 0.95 is dropped and the endpoint height is then not free.
            n_samples: M, samples of s per demonstration.
            by: resample by normalised "time" or "arc_length" (see `resample`).
            kind: label stored with the model.
        """
        demos = list(demos)
        check_ppca(len(demos), n_components, explained_variance)
        Y = np.stack([resample(as_demonstration(d, f"demonstration {i}"), n_samples, by).ravel()
                      for i, d in enumerate(demos)])
        b, W, sigma2, eigenvalues = ppca(Y, n_components, explained_variance)
        return cls(b, W, sigma2, eigenvalues, kind=kind, resample_by=by,
                   n_demonstrations=len(demos))

    # ---------------------------------------------------------------- properties

    @property
    def n_components(self) -> int:
        """k, the number of latent variables chi."""
        return self._W.shape[1]

    @property
    def n_samples(self) -> int:
        """M, the number of samples of s the model stores."""
        return self._b.shape[0] // 3

    @property
    def noise_variance(self) -> float:
        """sigma^2 (m^2): per-coordinate variance not explained by the k components."""
        return self._sigma2

    @property
    def eigenvalues(self) -> np.ndarray:
        """Raw eigenvalues lambda_1 >= lambda_2 >= ... of the sample covariance (1/N)."""
        return self._eigenvalues

    @property
    def component_variances(self) -> np.ndarray:
        """(k,) lambda_j - sigma^2: the variance along principal direction j that
        latent chi_j explains (= squared norm of column j of W over the M samples).
        The total variance along that direction is lambda_j (= this + sigma^2)."""
        return np.sum(self._W**2, axis=0)

    @property
    def explained_variance_ratio(self) -> np.ndarray:
        """(k,) lambda_j / sum(lambda): share of the total variance per kept direction."""
        return self._eigenvalues[: self.n_components] / self._eigenvalues.sum()

    @property
    def kind(self) -> str:
        return self._kind

    @property
    def resample_by(self) -> str:
        return self._resample_by

    @property
    def n_demonstrations(self) -> int:
        return self._n_demonstrations

    @property
    def sample_points(self) -> np.ndarray:
        """(M,) the values of s at which b and W are stored."""
        return np.linspace(0.0, 1.0, self.n_samples)

    @property
    def mean_samples(self) -> np.ndarray:
        """(M, 3) the mean trajectory b at the samples."""
        return self._b.reshape(-1, 3)

    @property
    def basis_samples(self) -> np.ndarray:
        """(M, 3, k) the basis W at the samples."""
        return self._W.reshape(-1, 3, self.n_components)

    # ---------------------------------------------------------------- evaluation

    def _stacked(self, s: float | np.ndarray, chi: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
        """(n, 2, 3, k+1): value and d/ds of [b | W] at s; (n, 2, 3): f and df/ds there
        for the latent values chi (b and db/ds when chi is None); whether s was scalar.

        Hot path of the controller (`spline`); the range check runs on a Python list
        because for the few values of s used per tick that beats numpy reductions.
        """
        s_array = np.asarray(s, dtype=np.float64)
        scalar = s_array.ndim == 0
        values = s_array.ravel()
        listed = values.tolist()
        lo, hi, total = min(listed), max(listed), sum(listed)
        if not (lo >= -S_TOLERANCE and hi <= 1.0 + S_TOLERANCE and total == total):
            raise RamoInputError(f"s: must lie in [0, 1], got values in [{lo}, {hi}] (sum {total})")
        if chi is None:
            chi = self._no_chi
        else:
            chi = np.asarray(chi, dtype=np.float64).ravel()
            if chi.size != self.n_components:
                raise RamoInputError(f"chi: expected {self.n_components} latent values, got {chi.size}")
        stacked, f_df = spline(self._coefficients, values, chi)
        return stacked.reshape(len(listed), 2, 3, -1), f_df.reshape(-1, 2, 3), scalar

    def evaluate_all(
        self, s: float | np.ndarray, chi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, df/ds, W) at s in one pass: shapes (n, 3), (n, 3), (n, 3, k).

        For scalar s the leading axis is dropped. Values of s within 1e-9 of [0, 1]
        are accepted (the end polynomials are extended that far, changing f by less
        than 1e-8 m); further outside is refused with RamoInputError.
        """
        stacked, f_df, scalar = self._stacked(s, chi)
        W = stacked[:, 0, :, 1:]
        if scalar:
            return f_df[0, 0], f_df[0, 1], W[0]
        return f_df[:, 0], f_df[:, 1], W

    def evaluate(self, s: float | np.ndarray, chi: np.ndarray) -> np.ndarray:
        """f(s, chi) = W(s) chi + b(s): (n, 3), or (3,) for scalar s."""
        return self.evaluate_all(s, np.asarray(chi, dtype=np.float64))[0]

    def derivative(self, s: float | np.ndarray, chi: np.ndarray) -> np.ndarray:
        """df/ds at (s, chi): (n, 3), or (3,) for scalar s."""
        return self.evaluate_all(s, np.asarray(chi, dtype=np.float64))[1]

    def mean(self, s: float | np.ndarray) -> np.ndarray:
        """b(s): (n, 3), or (3,) for scalar s."""
        stacked, _, scalar = self._stacked(s)
        return stacked[0, 0, :, 0] if scalar else stacked[:, 0, :, 0]

    def basis(self, s: float | np.ndarray) -> np.ndarray:
        """W(s) = df/dchi: (n, 3, k), or (3, k) for scalar s."""
        stacked, _, scalar = self._stacked(s)
        return stacked[0, 0, :, 1:] if scalar else stacked[:, 0, :, 1:]

    def basis_derivative(self, s: float | np.ndarray) -> np.ndarray:
        """dW/ds: (n, 3, k), or (3, k) for scalar s."""
        stacked, _, scalar = self._stacked(s)
        return stacked[0, 1, :, 1:] if scalar else stacked[:, 1, :, 1:]

    # ---------------------------------------------------------------- probability

    def _flat(self, demo: Demonstration | np.ndarray) -> np.ndarray:
        """A demonstration resampled the way the model's training data was, flattened."""
        return resample(as_demonstration(demo), self.n_samples, self._resample_by).ravel()

    def _posterior_solve(self, rhs: np.ndarray) -> np.ndarray:
        """(W^T W + sigma^2 I)^-1 rhs via the stored Cholesky factor."""
        L = self._posterior_precision_chol
        return np.linalg.solve(L.T, np.linalg.solve(L, rhs))

    def log_likelihood(self, demo: Demonstration | np.ndarray) -> float:
        """log N(y; b, C), C = W W^T + sigma^2 I, of the resampled demonstration y.

        Uses the matrix-inversion and determinant lemmas with the k x k matrix
        M = W^T W + sigma^2 I, never forming the 3M x 3M covariance.
        """
        d = self._flat(demo) - self._b
        D, k, sigma2 = d.size, self.n_components, self._sigma2
        Wt_d = self._W.T @ d
        mahalanobis = (d @ d - Wt_d @ self._posterior_solve(Wt_d)) / sigma2
        log_det = (D - k) * np.log(sigma2) + 2.0 * np.log(np.diag(self._posterior_precision_chol)).sum()
        return float(-0.5 * (D * np.log(2.0 * np.pi) + log_det + mahalanobis))

    def project(self, demo: Demonstration | np.ndarray) -> np.ndarray:
        """(k,) posterior mean E[chi | y] = M^-1 W^T (y - b) of a demonstration."""
        return self._posterior_solve(self._W.T @ (self._flat(demo) - self._b))

    def condition_on_points(self, s: float | np.ndarray, p_W: np.ndarray) -> np.ndarray:
        """(k,) most likely chi given f(s_i, chi) = p_i observed with noise sigma^2.

        Closed-form Gaussian conditioning with prior chi ~ N(0, I):
        chi = (W_o^T W_o + sigma^2 I)^-1 W_o^T (p - b_o), W_o and b_o stacked over the
        observed s_i. `p_W` has shape (3,) for scalar s, else (len(s), 3).
        """
        W_o = self.basis(np.atleast_1d(s)).reshape(-1, self.n_components)
        b_o = self.mean(np.atleast_1d(s)).reshape(-1)
        p = np.asarray(p_W, dtype=np.float64).reshape(-1)
        if p.shape != b_o.shape:
            raise RamoInputError(f"p_W: expected {b_o.size // 3} point(s) of 3 coordinates, got shape {np.shape(p_W)}")
        A = W_o.T @ W_o + self._sigma2 * np.eye(self.n_components)
        return np.linalg.solve(A, W_o.T @ (p - b_o))

    def condition_on_endpoint(self, p_end: np.ndarray, s: float = 1.0) -> np.ndarray:
        """(k,) most likely chi given that the trajectory passes p_end at s (default:
        its end); warm start for a controller. See `condition_on_points`."""
        return self.condition_on_points(float(s), p_end)

    def sample(self, rng: np.random.Generator, with_noise: bool = False) -> np.ndarray:
        """(M, 3) a random trajectory: chi ~ N(0, I), W chi + b (+ sigma eps if with_noise)."""
        y = self._W @ rng.standard_normal(self.n_components) + self._b
        if with_noise:
            y = y + np.sqrt(self._sigma2) * rng.standard_normal(y.size)
        return y.reshape(-1, 3)

    # ---------------------------------------------------------------- files

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Writes the model as NPZ (format_version 1); refuses an existing file unless
        `overwrite`. `load` returns an identical model (bitwise arrays)."""
        arrays = {"kind": np.array(self._kind), "resample_by": np.array(self._resample_by),
                  "n_demonstrations": np.array(self._n_demonstrations), "mean": self._b,
                  "W": self._W, "noise_variance": np.array(self._sigma2),
                  "eigenvalues": self._eigenvalues}
        return write_model_file(path, arrays, overwrite)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MotionModel":
        """Reads a model written by `save`; refuses anything else naming the file."""
        a = read_model_file(path)
        return cls(a["mean"], a["W"], float(a["noise_variance"]), a["eigenvalues"],
                   kind=str(a["kind"]), resample_by=str(a["resample_by"]),
                   n_demonstrations=int(a["n_demonstrations"]))
