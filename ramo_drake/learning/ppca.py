"""Maximum-likelihood probabilistic PCA in closed form (Tipping & Bishop 1999), of N
flattened demonstrations: the mean b, the basis W = U_k (Lambda_k - sigma^2 I)^(1/2)
and the isotropic noise variance sigma^2, the mean of the discarded eigenvalues of the
sample covariance (`ppca`), and the check of its arguments (`check_ppca`)."""

import typing

import numpy as np

from ramo_drake.config.errors import RamoInputError

NOISE_VARIANCE_FLOOR = 1e-10  # (10 um)^2: keeps the density proper if demos are rank-deficient


class PPCAFit(typing.NamedTuple):
    mean: np.ndarray  # (D,)
    W: np.ndarray  # (D, k)
    noise_variance: float
    eigenvalues: np.ndarray  # all the fit computed, descending (at most N)


def check_ppca(n_demonstrations: int, n_components: typing.Optional[int],
               explained_variance: float) -> None:
    """Refuses a fit of `n_components` (or by `explained_variance`) to
    `n_demonstrations`, naming the argument."""
    N = n_demonstrations
    if N < 2:
        raise RamoInputError(f"demonstrations: need at least 2 to learn a model, got {N}")
    if n_components is not None and not (1 <= n_components < N):
        raise RamoInputError(
            f"n_components: must be at least 1 and less than the number of "
            f"demonstrations ({N}), got {n_components}")
    if not (0.0 < explained_variance <= 1.0):
        raise RamoInputError(f"explained_variance: must be in (0, 1], got "
                             f"{explained_variance}")


def ppca(Y: np.ndarray, n_components: typing.Optional[int], explained_variance: float
         ) -> PPCAFit:
    """The PPCA of the rows of Y (N, D), with k = `n_components`, or if None the
    smallest k whose eigenvalues reach `explained_variance` of the total (at most
    N - 1). Refuses rows that do not differ."""
    N = Y.shape[0]
    check_ppca(N, n_components, explained_variance)
    b = Y.mean(axis=0)
    _, singular, Vt = np.linalg.svd(Y - b, full_matrices=False)
    eigenvalues = singular**2 / N  # of the ML sample covariance (1/N)
    total = float(eigenvalues.sum())
    if total <= NOISE_VARIANCE_FLOOR * Y.shape[1]:
        raise RamoInputError(
            "demonstrations: all are identical after resampling (they differ by less "
            "than 10 um); nothing to learn")
    if n_components is None:
        reached = np.cumsum(eigenvalues) / total >= explained_variance * (1 - 1e-12)
        n_components = min(int(np.argmax(reached)) + 1, N - 1)
    k, D = n_components, Y.shape[1]
    sigma2 = max((total - eigenvalues[:k].sum()) / (D - k), NOISE_VARIANCE_FLOOR)
    W = Vt[:k].T * np.sqrt(np.maximum(eigenvalues[:k] - sigma2, 0.0))
    return PPCAFit(b, W, float(sigma2), eigenvalues)
