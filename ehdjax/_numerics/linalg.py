"""Dense linear algebra of the implicit steps, without diffrax: an LU with its row
permutation computed once, and the generic factorisation of ``M/c - J``."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


class LUFactors(eqx.Module):
    """``P W = L U`` of a square matrix W, with the row permutation computed once.

    ``jax.scipy.linalg.lu_solve`` turns LAPACK's pivots into a permutation on every
    call, a sequential N-step loop; here it comes with the factorisation, and a solve is
    a gather and two triangular solves. W is never differentiated.
    """

    lu: jax.Array  # (n, n): L below the diagonal (unit diagonal implied), U on and above
    perm: jax.Array  # (n,) int: row i of P W is row perm[i] of W

    @classmethod
    def of(cls, w):
        lu, _, perm = jax.lax.linalg.lu(jax.lax.stop_gradient(w))
        return cls(lu, perm)

    def solve(self, b):
        """``W^-1 b`` for b of shape (n,)."""
        x = jax.lax.linalg.triangular_solve(self.lu, b[self.perm][:, None], left_side=True,
                                            lower=True, unit_diagonal=True)
        return jax.lax.linalg.triangular_solve(self.lu, x, left_side=True, lower=False)[:, 0]

    def solve_t(self, b):
        """``W^-T b`` for b of shape (n,)."""
        x = jax.lax.linalg.triangular_solve(self.lu, b[:, None], left_side=True,
                                            lower=False, transpose_a=True)
        x = jax.lax.linalg.triangular_solve(self.lu, x, left_side=True, lower=True,
                                            unit_diagonal=True, transpose_a=True)[:, 0]
        return jnp.zeros_like(x).at[self.perm].set(x)


def dense_factor(mass, f, t, y, c):
    """Factor ``W = M/c - df/dy`` by one dense LU of a forward-mode Jacobian (the generic
    choice; models with structure supply their own). Returns (solve, transpose solve)."""
    jac = jax.jacfwd(lambda yy: f(t, yy))(y)
    lu = LUFactors.of(mass / c - jac)
    return lu.solve, lu.solve_t
