"""Offline preference optimisation of many agents at once, in JAX.

A trajectory's log-likelihood under a policy is the sum over its steps of ``log pi(a_t | s_t)``
(``bench_mujoco.policy.log_prob``, brax's tanh-normal density of the stored pre-tanh action), and the
trajectory's length is its number of steps. The pair's log-likelihoods go to an ``mpo`` objective,
the same object an LLM recipe trains with. Training follows Table 6 of the thesis: minibatches of 2
pairs, Adam at 1e-3, gradients clipped to global norm 1.3, a stage plan of (objective, epochs).

The whole population of agents (seeds of a cell, later ES members) trains in one compiled program:
``jax.vmap`` over agents of one epoch's ``jax.lax.scan`` over minibatches. Each agent has its own
parameters, optimiser state and shuffling key; the data are shared. Python only loops over epochs (to
show progress and stop at the first non-finite loss, naming the stage, epoch and agent).

Stages: a two-step objective (``Objective.two_step``: DPO, IPO, SimPO, R-DPO, ...) trains after an SFT
stage, and the reference of the later stage is the policy at the end of the stage before it (the SFT
policy); a one-stage objective that needs a reference uses the starting policy. Each stage starts a
fresh optimiser. ``progress`` (TA-MPO) runs from 0 to 1 over each stage.

Only the MLP's kernels and biases train; the observation normaliser stays the starting agent's (TLA)
or is set from the dataset's observations (random initialisation, Hopper).

Reproducibility (docs/bench.md): XLA:CPU compiles for the host's instruction set and splits some
sums over its thread pool, and both change the last bits of the trained weights, which evaluation's
chaotic rollouts then grow into different returns. The commands (``mpo bench``, ``mpo discover``, the
benchmarks, the tests) pin both before JAX starts (``bench_mujoco.xla_cpu.pin_xla_cpu``); a library
call edits no environment variable, and ``train_agents`` records what was in effect.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np

import mpo
from mpo.errors import MPOError

from .policy import PolicyConfig, init_params, log_prob
from .xla_cpu import xla_cpu_in_effect

log = logging.getLogger("bench_mujoco.offline")


class NonFiniteLoss(MPOError):
    """Training produced a NaN or inf loss or gradient."""


@dataclasses.dataclass(frozen=True)
class Stage:
    objective: mpo.Objective  # with ``space``: the space's base objective (its class's flags)
    epochs: int
    name: str = ""
    learning_rate: float | None = None  # None: OptimizerSettings.learning_rate
    space: Any = None  # an mpo.search_space.SearchSpace: each agent trains with space.at(its own theta)
    # the objectives one compiled program holds, this stage's among them (``one_program``): the cells
    # of a run then compile the network's passes once for all their pair objectives
    program_objectives: tuple = ()


def objective_key(objective: mpo.Objective) -> str:
    """What identifies an objective for sharing programs and stages: its definition as sorted JSON."""
    import json

    return json.dumps(objective.to_dict(), sort_keys=True, default=str)


def one_program(objectives) -> tuple:
    """The distinct pair objectives among ``objectives``, for ``Stage.program_objectives``. SFT-like
    objectives (``chosen_only``) keep programs of their own, which skip the rejected side's backward
    pass. One program for all pair objectives compiles the network's passes once instead of once per
    objective (docs/discovery.md, "The inner loop", has what that saved)."""
    out = {}
    for obj in objectives:
        if not obj.chosen_only:
            out.setdefault(objective_key(obj), obj)
    return tuple(out.values())


@dataclasses.dataclass(frozen=True)
class OptimizerSettings:
    minibatch_size: int = 2
    learning_rate: float = 1e-3
    max_grad_norm: float = 1.3


def split_params(params: Mapping[str, np.ndarray]) -> tuple[dict, dict]:
    """(trainable MLP tensors, fixed normaliser tensors)."""
    train = {k: v for k, v in params.items() if k.startswith("policy/")}
    fixed = {k: v for k, v in params.items() if k.startswith("normalizer/")}
    return train, fixed


def dataset_normalizer(obs: np.ndarray, lengths: np.ndarray) -> dict[str, np.ndarray]:
    """Mean and std of the observations actually visited (steps before each trajectory's end)."""
    T = obs.shape[-2]
    mask = np.arange(T)[None, :] < lengths.reshape(-1)[:, None]
    x = obs.reshape(-1, T, obs.shape[-1])[mask]
    std = np.maximum(x.std(0), 1e-3)
    return {"normalizer/mean": x.mean(0).astype(np.float32), "normalizer/std": std.astype(np.float32)}


def initial_params(config: PolicyConfig, n_agents: int, init: str | Mapping[str, np.ndarray], seed: int,
                   normalizer: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Stacked parameters (leading axis = agent): copies of a given policy, or brax-style random ones."""
    if isinstance(init, str):
        if init != "random":
            raise ValueError(f"init must be 'random' or a parameter mapping, got {init!r}")
        # A stride rather than numpy's SeedSequence, on purpose: agents of different seeds never share a
        # stream while n_agents < 100_003, and every published bench agent was drawn this way
        # (SeedSequence would redraw them all, and every table in docs/ with them).
        agents = [init_params(config, seed=seed * 100_003 + i) for i in range(n_agents)]
        if normalizer is not None:
            for a in agents:
                a.update({k: np.asarray(v, np.float32) for k, v in normalizer.items()})
        return {k: np.stack([a[k] for a in agents]) for k in agents[0]}
    return {k: np.repeat(np.asarray(v, np.float32)[None], n_agents, 0) for k, v in init.items()}


def trajectory_logp(params, obs, raw, lengths, config: PolicyConfig, rows: bool = False):
    """Sum of per-step log-likelihoods over the steps before each trajectory's end: (..., T, *) -> (...).

    ``rows``: run the network on the steps flattened to one axis of rows, (..., T, *) -> (rows, *).
    The values are the same; in a gradient XLA:CPU then gives every layer's elementwise passes and
    bias sums one shape and merges more of them, which speeds the stacked pass of ``_pair_logps`` (its
    weights differ in the last bits: sums taken in another order) and slows SFT's two separate passes,
    so those keep the trajectory axes (docs/discovery.md, "The inner loop", has the measurements)."""
    import jax.numpy as jnp

    steps = obs.shape[:-1]  # (..., T)
    if rows:
        obs, raw = obs.reshape(-1, obs.shape[-1]), raw.reshape(-1, raw.shape[-1])
    lp = log_prob(jnp, params, obs, raw, config).reshape(steps)  # a reshape to its own shape is no operation
    mask = jnp.arange(steps[-1]) < lengths[..., None]
    return jnp.sum(jnp.where(mask, lp, 0.0), axis=-1)


def _pair_logps(params, data, idx, config, together: bool = True):
    """(chosen, rejected) trajectory log-likelihoods of the rows ``idx``. ``together``: one pass over
    the stacked trajectories (half the program to compile, and a little faster); apart, for a loss of
    the chosen alone (SFT), whose gradient then skips the rejected trajectories."""
    import jax.numpy as jnp

    if not together:
        lc = trajectory_logp(params, data["obs_c"][idx], data["raw_c"][idx], data["len_c"][idx], config)
        lr = trajectory_logp(params, data["obs_r"][idx], data["raw_r"][idx], data["len_r"][idx], config)
        return lc, lr
    n = idx.shape[0]
    both = [jnp.concatenate([data[f"{k}_c"][idx], data[f"{k}_r"][idx]]) for k in ("obs", "raw", "len")]
    logps = trajectory_logp(params, *both, config, rows=True)
    return logps[:n], logps[n:]


class AgentState(NamedTuple):
    """What each agent carries from one optimiser step to the next, stacked on a leading agent axis."""

    train: Any  # the trained parameters (the MLP's kernels and biases), a dict of arrays
    fixed: Any  # the parameters that stay (the observation normaliser)
    opt_state: Any  # Adam's (clipped), fresh at each stage
    key: Any  # the shuffling key, uint32 (2,)


class StageInputs(NamedTuple):
    """What a stage gives each of its agents every epoch (leading agent axis, or None)."""

    ref: Any = None  # (N, 2) the pairs' log-likelihoods under the stage's reference, if its objective reads one
    theta: Any = None  # (d,) the agent's point of a searched space (an ES member's objective)


class EpochArgs(NamedTuple):
    """What the whole stack shares in one epoch; traced, so stages of any length and rate share a program."""

    epoch: Any  # the epoch's index in its stage
    stage_steps: Any  # the stage's optimiser steps (TA-MPO's progress runs from 0 to 1 over them)
    which: Any  # the branch of a program that holds several pair objectives (``one_program``); 0 otherwise
    learning_rate: Any


@dataclasses.dataclass(frozen=True)
class ProgramSpec:
    """What an epoch program is compiled for. Equal specs share one compiled program: every SFT stage
    before a two-step objective (whatever its length), the pair objectives of one ``one_program``, and a
    search's every candidate and generation. The objects it is built from ride along, outside equality."""

    objectives: tuple  # objective_key of each objective the program holds
    space: tuple | None  # (kind, names) of a searched space
    config: PolicyConfig
    optimizer: OptimizerSettings  # learning_rate None: the rate is an argument (EpochArgs)
    n_rows: int
    with_reference: bool
    objective: Any = dataclasses.field(default=None, compare=False)
    program: tuple = dataclasses.field(default=(), compare=False)
    search: Any = dataclasses.field(default=None, compare=False)

    @classmethod
    def of(cls, objective: mpo.Objective, config: PolicyConfig, optimizer: OptimizerSettings, n_rows: int,
           with_reference: bool, space=None, objectives: tuple = ()) -> "ProgramSpec":
        whats = objectives or (objective if space is None else space.base,)
        return cls(tuple(objective_key(w) for w in whats), None if space is None else (space.kind, space.names),
                   config, dataclasses.replace(optimizer, learning_rate=None), n_rows, with_reference,
                   objective, tuple(objectives), space)


class EpochProgram(NamedTuple):
    """An optax-style pair for a stack of agents, both jitted: ``init(train, fixed, keys) -> AgentState``
    (a fresh optimiser) and ``epoch(state, inputs, data, args) -> (state, metrics)``."""

    init: Callable
    epoch: Callable


@functools.lru_cache(maxsize=64)
def epoch_program(spec: ProgramSpec) -> EpochProgram:
    """``make_epoch_program``, compiled once per spec (the 64 most recent are kept)."""
    return make_epoch_program(spec)


def make_epoch_program(spec: ProgramSpec) -> EpochProgram:
    """The epoch of a stack of agents: ``jax.vmap`` over agents of a ``jax.lax.scan`` over one epoch's
    minibatches, each agent with its own ``AgentState`` and ``StageInputs``; ``data`` and ``EpochArgs``
    are shared. With ``spec.program`` (pair objectives, ``one_program``) the loss is a ``lax.switch``
    over them on ``args.which``, one branch for the whole stack, so only the chosen objective runs;
    with ``spec.search`` each agent's loss is ``space.at(inputs.theta)``, so a whole ES population is
    one program. Metrics per agent and step: loss, the pair's log-likelihoods, accuracy, gradient norm."""
    import jax
    import jax.numpy as jnp
    import optax

    objective, objectives, space, optimizer = spec.objective, spec.program, spec.search, spec.optimizer
    if any(o.chosen_only for o in objectives):
        raise ValueError("objectives: chosen-only objectives (SFT) keep a program of their own (one_program)")
    n_rows, mb = spec.n_rows, optimizer.minibatch_size
    steps = n_rows // mb

    def adam(learning_rate):  # Table 6's optimiser; the rate only scales updates, so init ignores it
        return optax.chain(optax.clip_by_global_norm(optimizer.max_grad_norm), optax.adam(learning_rate))

    def pair_loss(obj, lc, lr, ref_rows, len_rows, progress):
        kw = {}
        if obj.needs_reference:
            kw.update(ref_logp_chosen=ref_rows[:, 0], ref_logp_rejected=ref_rows[:, 1])
        # lengths (steps) always: objectives that do not use them ignore them
        kw.update(len_chosen=len_rows[0], len_rejected=len_rows[1])
        if obj.needs_progress:
            kw.update(progress=jnp.full(lc.shape, progress, lc.dtype))
        return jnp.mean(obj(mpo.PairBatch(lc, lr, **kw)))

    def loss_fn(train, fixed, data, idx, inputs: StageInputs, progress, which):
        params = {**train, **fixed}
        together = space is not None or bool(objectives) or not objective.chosen_only
        lc, lr = _pair_logps(params, data, idx, config=spec.config, together=together)
        ref_rows = None if inputs.ref is None else inputs.ref[idx]
        len_rows = jnp.stack([data["len_c"][idx], data["len_r"][idx]]).astype(lc.dtype)
        if space is not None:
            loss = pair_loss(space.at(inputs.theta), lc, lr, ref_rows, len_rows, progress)
        elif objectives:
            branches = [functools.partial(pair_loss, o) for o in objectives]
            loss = jax.lax.switch(which, branches, lc, lr, ref_rows, len_rows, progress)
        else:
            loss = pair_loss(objective, lc, lr, ref_rows, len_rows, progress)
        return loss, (lc, lr)

    def one_agent_epoch(state: AgentState, inputs: StageInputs, data, args: EpochArgs):
        opt = adam(args.learning_rate)
        key, sub = jax.random.split(state.key)
        order = jax.random.permutation(sub, n_rows)[: steps * mb].reshape(steps, mb)

        def step(carry, xs):
            train, opt_state = carry
            idx, i = xs
            progress = jnp.minimum((args.epoch * steps + i) / jnp.maximum(args.stage_steps - 1, 1), 1.0)
            (loss, (lc, lr)), grads = jax.value_and_grad(loss_fn, has_aux=True)(train, state.fixed, data, idx, inputs,
                                                                                    progress, args.which)
            updates, opt_state = opt.update(grads, opt_state, train)
            train = optax.apply_updates(train, updates)
            gnorm = optax.tree.norm(grads)
            return (train, opt_state), {"loss": loss, "logp_chosen": jnp.mean(lc), "logp_rejected": jnp.mean(lr),
                                        "accuracy": jnp.mean((lc > lr).astype(lc.dtype)), "grad_norm": gnorm}

        (train, opt_state), metrics = jax.lax.scan(step, (state.train, state.opt_state), (order, jnp.arange(steps)))
        return AgentState(train, state.fixed, opt_state, key), metrics

    per_agent = StageInputs(ref=0 if spec.with_reference else None, theta=0 if space is not None else None)
    epoch = jax.jit(jax.vmap(one_agent_epoch, in_axes=(0, per_agent, None, None)))
    init_opt = jax.vmap(adam(0.0).init)  # the rate only scales updates: init's state is the same for any

    @jax.jit  # jitted: op by op it took most of a second
    def init(train, fixed, keys) -> AgentState:
        return AgentState(train, fixed, init_opt(train), keys)

    return EpochProgram(init, epoch)


def _stage_program(stage: Stage, where: str, si: int) -> tuple[tuple, int]:
    """(the objectives of the stage's program, the index of its own among them); ((), 0) for a program
    of its own (no ``program_objectives``, a chosen-only objective, or a searched space)."""
    if stage.space is not None or not stage.program_objectives or stage.objective.chosen_only:
        return (), 0
    names = [objective_key(o) for o in stage.program_objectives]
    own = objective_key(stage.objective)
    if own not in names:
        raise ValueError(f"{where}: stage {si} ({stage.name or stage.objective.name}): its objective is not among "
                         "its program_objectives")
    return tuple(stage.program_objectives), names.index(own)


def reference_logps(params_stack, data, config: PolicyConfig, chunk: int = 64):
    """(A, N, 2) log-likelihoods of every pair under each agent's current policy (no gradient)."""
    import jax.numpy as jnp

    n = data["obs_c"].shape[0]
    out = [_reference_chunk_fn()(params_stack, data, jnp.arange(s, min(s + chunk, n)), config)
           for s in range(0, n, chunk)]
    return jnp.concatenate(out, axis=1)


@functools.cache
def _reference_chunk_fn():
    """One jitted program for ``reference_logps``'s chunks, compiled once per shape and config
    (a function jitted inside ``reference_logps`` compiled again for every stage of every cell)."""
    import jax
    import jax.numpy as jnp

    def one(params, data, idx, config):
        return jnp.stack(_pair_logps(params, data, idx, config), -1)

    return jax.jit(jax.vmap(one, in_axes=(0, None, None, None)), static_argnums=3)


def shard_agents(tree):
    """Place arrays with a leading agent axis across all local devices (a mesh with one "agents"
    axis), so a population trains on every device in one program; unchanged on one device or when the
    agents do not split evenly. The shared data stay replicated; jit propagates the sharding.
    Returns (tree, number of devices the agents are spread over)."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    n = jax.local_device_count()
    leaves = [x for x in jax.tree_util.tree_leaves(tree) if getattr(x, "ndim", 0) > 0]
    if n == 1 or not leaves or leaves[0].shape[0] % n:
        return tree, 1
    mesh = Mesh(np.array(jax.local_devices()), ("agents",))  # automatic axis: jit propagates it

    def put(x):
        return jax.device_put(x, NamedSharding(mesh, PartitionSpec("agents"))) if getattr(x, "ndim", 0) else x

    return jax.tree_util.tree_map(put, tree), n


def train_agents(data: Mapping[str, np.ndarray], stages: Sequence[Stage], config: PolicyConfig,
                 params: Mapping[str, np.ndarray], optimizer: OptimizerSettings = OptimizerSettings(), seed: int = 0,
                 progress_fn: Callable[[int], Any] | None = None, where: str = "", theta=None, keys=None,
                 on_non_finite: str = "raise", on_epoch: Callable | None = None) -> tuple[dict, dict]:
    """Train the stacked agents ``params`` (leading axis A) through ``stages`` on the preference data.

    ``data``: obs_c, raw_c, len_c, obs_r, raw_r, len_r (numpy). Returns (final stacked params as numpy,
    metrics: per stage, per-epoch means over steps, per agent). ``progress_fn(n)`` is called after each
    epoch with the number of epochs done so far (for a progress bar).

    A search passes ``theta`` (A, d): the objective coordinates of each agent, used by stages with a
    ``space``; ``keys`` (A, 2) the agents' shuffling keys (default: split from ``seed``), so antithetic
    partners can share theirs. ``on_non_finite``: "raise" stops at the first non-finite loss or
    gradient (naming stage, epoch, agent and step); "flag" lets the other agents train on and lists
    the failed ones in ``metrics["non_finite"]`` ({agent: where}), as a search needs.

    ``on_epoch(stage_index, epoch, params, keys, rows)`` is called after each epoch with the stacked
    parameters and shuffling keys (device arrays; copy what you keep) and the stage's per-epoch metric
    rows so far: the state another run can start from (``keys=``, ``params=``) to continue exactly as
    this one would."""
    xla_cpu = xla_cpu_in_effect()  # recorded beside the results; the commands pin it (bench_mujoco.xla_cpu)
    import jax
    import jax.numpy as jnp

    if on_non_finite not in ("raise", "flag"):
        raise ValueError(f"on_non_finite: 'raise' or 'flag', got {on_non_finite!r}")
    n_rows = int(data["obs_c"].shape[0])
    if n_rows < optimizer.minibatch_size:
        raise MPOError(f"{where}: the dataset has {n_rows} rows, fewer than one minibatch ({optimizer.minibatch_size})")
    jdata = {k: jnp.asarray(v) for k, v in data.items()}
    n_agents = next(iter(params.values())).shape[0]
    train, fixed = split_params({k: jnp.asarray(v) for k, v in params.items()})
    if keys is None:
        keys = jax.random.split(jax.random.PRNGKey(seed), n_agents)
    keys = jnp.asarray(keys, jnp.uint32)
    theta = None if theta is None else jnp.asarray(theta, jnp.float32)
    (train, fixed, keys, theta), n_devices = shard_agents((train, fixed, keys, theta))
    start_policy = {**train, **fixed}
    history, failed = [], {}
    t0 = time.time()
    done_epochs = 0
    for si, stage in enumerate(stages):
        obj = stage.objective
        if stage.space is not None and theta is None:
            raise ValueError(f"{where}: stage {si} searches a space; pass theta (agents x {stage.space.dim})")
        held, which = _stage_program(stage, where, si)
        ref = None
        if obj.needs_reference:
            # the SFT policy of the stage before, or the starting policy for a first stage
            ref_params = {**train, **fixed} if si > 0 else start_policy
            ref = reference_logps(ref_params, jdata, config)
        elif any(o.needs_reference for o in held):  # the program reads a reference; this objective's branch does not
            ref = jnp.zeros((n_agents, n_rows, 2), jnp.float32)
        steps_per_epoch = n_rows // optimizer.minibatch_size
        st_optimizer = optimizer if stage.learning_rate is None else dataclasses.replace(optimizer, learning_rate=stage.learning_rate)
        program = epoch_program(ProgramSpec.of(obj, config, st_optimizer, n_rows, ref is not None, stage.space, held))
        state = program.init(train, fixed, keys)
        inputs = StageInputs(ref, theta if stage.space is not None else None)
        rows = []
        for e in range(stage.epochs):
            state, m = program.epoch(state, inputs, jdata, EpochArgs(e, steps_per_epoch * stage.epochs, which,
                                                                     st_optimizer.learning_rate))
            train, keys = state.train, state.key
            m = {k: np.asarray(v) for k, v in m.items()}  # (A, steps)
            bad = ~np.isfinite(m["loss"]) | ~np.isfinite(m["grad_norm"])
            for a, s in np.argwhere(bad):
                a, s = int(a), int(s)
                if a in failed:
                    continue
                msg = (f"{where}: stage {si} ({stage.name or obj.name}), epoch {e}, agent {a}, step {s}: "
                       f"the loss or its gradient is not finite (loss {m['loss'][a, s]})")
                if on_non_finite == "raise":
                    raise NonFiniteLoss(f"{msg}. Lower the learning rate or the objective's beta, or use "
                                        "squash_density for probability-domain objectives")
                failed[a] = msg
            rows.append({k: v.mean(1).tolist() for k, v in m.items()})
            done_epochs += 1
            if on_epoch is not None:
                on_epoch(si, e, {**train, **fixed}, keys, rows)
            if progress_fn is not None:
                progress_fn(done_epochs)
        history.append({"stage": stage.name or obj.name, "objective": obj.to_dict(), "epochs": stage.epochs,
                        "learning_rate": st_optimizer.learning_rate, "searched": stage.space is not None,
                        "steps_per_epoch": steps_per_epoch, "per_epoch": rows})
    final = {k: np.asarray(v) for k, v in {**train, **fixed}.items()}
    out = {"stages": history, "wall_s": round(time.time() - t0, 2), "agents": int(n_agents),
           "xla_cpu": {**xla_cpu, "backend": jax.default_backend(), "devices": n_devices}}
    if on_non_finite == "flag":
        out["non_finite"] = {str(a): msg for a, msg in sorted(failed.items())}
    return final, out
