"""The motion model's interpolation between its samples: cubic Hermite splines with
Catmull-Rom tangents (`hermite_coefficients`), and their evaluation at a batch of s
values in one compiled pass of Horner's rule (`spline`)."""

import typing

import numpy as np

from ramo_drake.geometry.jit import kernel


@kernel
def spline(coefficients: np.ndarray, s: np.ndarray, chi: np.ndarray
            ) -> typing.Tuple[np.ndarray, np.ndarray]:
    """The stacked spline at the values s (n,): its columns (value|d/ds, axis, j) as
    (n, 2*3*(k+1)), and their sums with the weights [1, chi] over j, f and df/ds (n, 6).

    `coefficients` (M-1, 2*3*(k+1), 4) holds each interval's cubic in the local u in
    [0, 1]; s in [-1e-9, 0) falls in the first interval (truncation) and s = 1 at the
    end of the last, whose polynomials extend by at most 1e-9 in s beyond it.
    """
    intervals, columns = coefficients.shape[0], chi.shape[0] + 1
    stacked = np.empty((s.shape[0], coefficients.shape[1]))
    f_df = np.zeros((s.shape[0], coefficients.shape[1] // columns))
    for n in range(s.shape[0]):
        x = s[n] * intervals
        i = min(int(x), intervals - 1)
        u = x - i
        for r in range(coefficients.shape[1]):
            c = coefficients[i, r]
            value = c[0] + u * (c[1] + u * (c[2] + u * c[3]))
            stacked[n, r] = value
            j = r % columns
            f_df[n, r // columns] += value if j == 0 else value * chi[j - 1]
    return stacked, f_df


def hermite_coefficients(samples: np.ndarray) -> typing.Tuple[np.ndarray, np.ndarray]:
    """Per-interval cubic coefficients of a Catmull-Rom spline through uniform samples.

    `samples` (M, c) at s_i = i / (M - 1). Returns (value, derivative), each
    (M-1, 4, c): on interval i with local u in [0, 1],
    value(u) = sum_p value[i, p] u^p and d value / ds = sum_p derivative[i, p] u^p.
    Tangents are central differences (one-sided at the ends), so the spline is C1.
    """
    M = samples.shape[0]
    h = 1.0 / (M - 1)
    tangent = np.gradient(samples, h, axis=0, edge_order=1) * h  # d/du, per interval
    y0, y1, m0, m1 = samples[:-1], samples[1:], tangent[:-1], tangent[1:]
    value = np.stack([y0, m0, 3 * (y1 - y0) - 2 * m0 - m1, 2 * (y0 - y1) + m0 + m1], axis=1)
    derivative = np.stack([value[:, 1], 2 * value[:, 2], 3 * value[:, 3], np.zeros_like(y0)],
                          axis=1) / h
    return value, derivative

