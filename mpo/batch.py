"""The input of every objective: log-likelihoods of preference pairs (and what some objectives need)."""

from __future__ import annotations

from typing import Any, NamedTuple


class PairBatch(NamedTuple):
    """Per-pair inputs, each of shape (B,), in the caller's framework (NumPy, JAX or PyTorch).

    logp_chosen, logp_rejected:   log pi(tau_w), log pi(tau_l): summed over tokens or steps.
    ref_logp_chosen/_rejected:    log pi_ref of the same; needed when ``objective.needs_reference``.
    len_chosen, len_rejected:     number of tokens or steps; needed by length-normalised objectives.
    progress:                     training progress t in [0, 1] (a number or an array), for TA-MPO.

    A NamedTuple, so it is a JAX pytree as it is (``jax.vmap``/``jax.jit`` accept it; None fields
    are empty subtrees) and needs no framework import here.
    """

    logp_chosen: Any
    logp_rejected: Any
    ref_logp_chosen: Any = None
    ref_logp_rejected: Any = None
    len_chosen: Any = None
    len_rejected: Any = None
    progress: Any = None
