"""``mpo bench ...``: the MuJoCo bench's commands. Light at import time (argparse only); jax, brax and
mujoco load inside the commands, so ``mpo objectives`` stays fast.

    mpo bench RECIPE [key.sub=value ...] [--dry-run]     (= mpo bench run RECIPE ...)
        a comparison: datasets, offline training of every (setting, objective) cell, evaluation, table
    mpo bench dataset RECIPE [key.sub=value ...]
        only build (or find in the cache) the recipe's datasets and print their folders and statistics

    mpo bench experts --task ant --out DIR [--steps N] [--max-wall-minutes M] [--seed S] [--set key=value]
        train an expert with brax PPO (mjx engine); checkpoints + manifest with returns
    mpo bench evaluate CHECKPOINT [--episodes 100] [--engines mujoco mjx] [--tasks tla ant]
        evaluate a checkpoint on its related tasks and engines; writes the returns into its manifest
    mpo bench tasks
        the tasks and their parameters
"""

from __future__ import annotations

import json
import logging

from mpo.cli_args import add_recipe_arguments, recipe_command

log = logging.getLogger("bench_mujoco.cli")


def _pin_xla_cpu() -> None:
    """XLA:CPU pinned to the host-independent settings before anything starts JAX (``bench_mujoco.xla_cpu``)."""
    from .xla_cpu import pin_xla_cpu

    pin_xla_cpu()


def _parse_sets(items):
    from mpo.recipe import parse_key_values

    return dict(parse_key_values(items, "--set"))


def cmd_experts(args) -> int:
    import dataclasses

    from mpo.errors import ConfigError

    from . import experts
    from .tasks import get_task

    task = get_task(args.task, **_parse_sets(args.task_set))
    _pin_xla_cpu()
    ppo = dataclasses.replace(experts.DEFAULTS.get(task.name, experts.PPOSettings()))
    fields = {f.name for f in dataclasses.fields(ppo)}
    for k, v in _parse_sets(args.set).items():
        if k not in fields:
            from mpo.errors import nearest

            raise ConfigError(f"--set {k}: not a PPO setting; settings are {', '.join(sorted(fields))}."
                              f"{nearest(k, fields)}")
        setattr(ppo, k, v)
    if args.steps:
        ppo.num_timesteps = int(args.steps)
    out = args.out or f"runs/experts/{args.label or task.name}"
    init = None
    if args.init:
        from .recipe import find_path

        init = find_path(args.init, ".")  # a folder, or a shipped expert's name (ant_original)
        if init is None:
            raise ConfigError(f"--init {args.init}: no such checkpoint folder (nor a shipped expert of that name)")
    man = experts.train_expert(task.name, out, seed=args.seed, ppo=ppo,
                               max_wall_s=args.max_wall_minutes * 60 if args.max_wall_minutes else None,
                               task_overrides=_parse_sets(args.task_set), eval_episodes=args.episodes,
                               eval_engines=tuple(args.engines), label=args.label,
                               init=init)
    print(f"wrote {out}/policy.safetensors and {out}/manifest.json ({man['status']}, {man['steps']} steps)")
    for t, by_engine in (man.get("returns") or {}).items():
        for e, by_mode in by_engine.items():
            for m, r in by_mode.items():
                print(f"  {t:<7} {e:<7} {m:<13} {r['mean']:9.1f} +- {r['se']:.1f}  (n={r['n']})")
    return 0


def cmd_evaluate(args) -> int:
    from . import experts

    _pin_xla_cpu()
    man = experts.evaluate_into_manifest(args.checkpoint, episodes=args.episodes, engines=tuple(args.engines),
                                         seed=args.seed, tasks=tuple(args.tasks) if args.tasks else None)
    print(json.dumps(man["returns"], indent=1))
    return 0


def _pin_before_run(args) -> None:
    _pin_xla_cpu()


cmd_run = recipe_command("bench_mujoco.runner:load_recipe", "bench_mujoco.recipe:resolved", "bench_mujoco.runner:run",
                         "table.md, plot.png, results.json", _pin_before_run)


def cmd_dataset(args) -> int:
    from .runner import build_datasets, load_recipe
    from .tasks import get_task

    r = load_recipe(args.recipe, args.overrides)
    _pin_xla_cpu()
    for pool, folder in build_datasets(r, get_task(r.task, **r.task_params)).items():
        doc = json.loads((folder / "dataset.json").read_text())
        print(f"{pool}: {folder}")
        print(f"  returns: good {doc['returns']['good']}, bad {doc['returns']['bad']}")
        for name, lab in doc["labels"].items():
            print(f"  {name}: chosen has the higher return {lab['chosen_has_higher_return']:.3f}, "
                  f"flipped {lab['flipped']:.3f}, pairs {lab['pairs']}")
    return 0


def cmd_tasks(args) -> int:
    from .tasks import TASKS

    for name, t in TASKS.items():
        print(f"{name}: {json.dumps(t.to_dict())}")
    return 0


SUBCOMMANDS = ("run", "dataset", "experts", "evaluate", "tasks")


def expand_argv(argv: list[str]) -> list[str]:
    """``mpo bench RECIPE ...`` is ``mpo bench run RECIPE ...`` (the contract's short form)."""
    argv = list(argv)
    i = next((k for k, a in enumerate(argv) if not a.startswith("-")), None)
    if i is not None and argv[i] == "bench" and i + 1 < len(argv):
        nxt = argv[i + 1]
        if not nxt.startswith("-") and nxt not in SUBCOMMANDS:
            argv.insert(i + 1, "run")
    return argv


def register(sub) -> None:
    from mpo.cli_args import non_negative_int, positive_float, positive_int

    p = sub.add_parser("bench", help="the MuJoCo diagnostic bench (TLA, Hopper): mpo bench RECIPE, experts, datasets",
                       description="mpo bench RECIPE runs a comparison (the same as mpo bench run RECIPE).")
    bsub = p.add_subparsers(dest="bench_command", required=True)

    for name, fn, text in (("run", cmd_run, "run a comparison from a recipe (kind: mujoco): datasets, training, "
                                            "evaluation, table.md and plot.png"),
                           ("dataset", cmd_dataset, "build (or reuse from the cache) a recipe's preference datasets")):
        s = bsub.add_parser(name, help=text)
        if name == "run":
            add_recipe_arguments(s, "a bench (kind: mujoco)", "training.agents=5, dataset.rows=64")
        else:
            s.add_argument("recipe", help="a bench recipe YAML file (recipes/mujoco/...)")
            s.add_argument("overrides", nargs="*", metavar="key.sub=value",
                           help="recipe overrides, values read as YAML (training.agents=5, dataset.rows=64)")
        s.set_defaults(fn=fn)

    s = bsub.add_parser("experts", help="train an expert with brax PPO (mjx engine) and write checkpoint + manifest")
    s.add_argument("--task", required=True, help="ant, tla or hopper")
    s.add_argument("--out", help="output folder (default runs/experts/<label or task>)")
    s.add_argument("--label", help="name of the agent in its manifest (e.g. original, target, expert, bad)")
    s.add_argument("--seed", type=non_negative_int, default=0)
    s.add_argument("--init", metavar="CHECKPOINT", help="start from this checkpoint folder (policy, normaliser, "
                   "value if present) instead of a random policy; e.g. the TLA target from the original agent")
    s.add_argument("--steps", type=positive_float, help="total environment steps (default: the task's PPO setting)")
    s.add_argument("--max-wall-minutes", type=positive_float, help="stop cleanly (after a checkpoint) once this is spent")
    s.add_argument("--episodes", type=positive_int, default=100, help="evaluation episodes per task and engine (default 100)")
    s.add_argument("--engines", nargs="+", default=["mujoco", "mjx"], choices=["mujoco", "mjx"])
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="a PPO setting (repeatable), e.g. num_envs=512")
    s.add_argument("--task-set", action="append", metavar="KEY=VALUE", help="a task parameter, e.g. leg_penalty=2")
    s.set_defaults(fn=cmd_experts)

    s = bsub.add_parser("evaluate", help="evaluate a checkpoint folder; writes returns into its manifest")
    s.add_argument("checkpoint")
    s.add_argument("--episodes", type=positive_int, default=100)
    s.add_argument("--engines", nargs="+", default=["mujoco", "mjx"], choices=["mujoco", "mjx"])
    s.add_argument("--tasks", nargs="+", help="tasks to evaluate on (default: the checkpoint's related tasks)")
    s.add_argument("--seed", type=non_negative_int, default=0)
    s.set_defaults(fn=cmd_evaluate)

    s = bsub.add_parser("tasks", help="list the bench's tasks and their parameters")
    s.set_defaults(fn=cmd_tasks)
