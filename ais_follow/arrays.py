"""The array namespace of the physics: numpy, or ``jax.numpy`` where the inputs are JAX arrays.

Every function of :mod:`ais_follow.sim.dynamics`, :mod:`ais_follow.sim.processes`,
:mod:`ais_follow.reward.function` and the simulator step asks :func:`namespace` which module
its inputs belong to and computes with that one, so one implementation serves the numpy
reference path and the jitted JAX path (:mod:`ais_follow.sim.jax_backend`). JAX is never
imported here: an input can only be a JAX array if the caller has imported JAX already.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np


def namespace(*values: Any) -> ModuleType:
    """``jax.numpy`` if any of ``values`` is a JAX array (a tracer under ``jit`` too), else numpy.

    Parameters
    ----------
    *values
        Arrays, scalars or ``None``; only their types are looked at.
    """
    jax = sys.modules.get("jax")
    if jax is not None:
        array_type = jax.Array
        for value in values:
            if isinstance(value, array_type):
                return jax.numpy
    return np


def where_computed(
    xp: ModuleType,
    mask: Any,
    compute: Callable[..., Any],
    arrays: tuple[Any, ...],
    otherwise: Any,
) -> Any:
    """``compute(*arrays)`` where ``mask`` holds, ``otherwise`` elsewhere (a new array).

    ``compute`` must be elementwise. Under numpy it runs on the masked elements only (and not
    at all where none is masked); under JAX it runs on all of them and ``where`` selects, as
    ``jit`` needs fixed shapes, inside a ``lax.cond`` that skips it where none is masked (under
    ``vmap`` the cond becomes a select, and it always runs). Both give the same values where
    ``mask`` holds.

    Parameters
    ----------
    xp
        The namespace of the arrays.
    mask
        Boolean array of the batch shape.
    compute
        Elementwise function of ``arrays``.
    arrays
        Arrays of the batch shape (broadcast to it).
    otherwise
        Values where ``mask`` is false, of the batch shape.
    """
    if xp is np:
        if not np.any(mask):
            return otherwise
        shape = np.shape(mask)
        picked = compute(*(np.broadcast_to(a, shape)[mask] for a in arrays))
        out = np.array(otherwise, dtype=float, copy=True)
        out[mask] = picked
        return out
    import jax

    return jax.lax.cond(
        xp.any(mask),
        lambda: xp.where(mask, compute(*arrays), otherwise),
        lambda: xp.asarray(otherwise, dtype=float),
    )
