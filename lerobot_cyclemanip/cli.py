"""The `cyclemanip` command.

    cyclemanip generate --task bottle_shaking --episodes 100 --cycles 1-8 --root DIR --repo-id ORG/NAME
                        [--workers 2] [--seed 0] [--push-to-hub] [--overwrite]
                        [--state-only | --cloud-only] [--noise SIGMA [--noise-fraction F] [--noise-rho R]] [--hold-steps 20]
                        [--shard I/K]        only the episodes i with i mod K == I (one machine's part)
    cyclemanip merge --root OUT --repo-id ORG/NAME SHARD_ROOT...  [--overwrite]
                                             join the K shards into the dataset the unsharded command writes
    cyclemanip stats --root DIR [--plot F]   cycle statistics of a generated dataset (and a PNG)
    cyclemanip push --root DIR --repo-id ORG/NAME [--private]
    cyclemanip generate --task all ...       one dataset per task, in ROOT/<task>
    cyclemanip demo [--out DIR]              a small dataset of each task, its statistics, then a shipped
                                             trained policy on a fresh seed (video, report, rerun file)
    cyclemanip tasks                         the registered tasks
    cyclemanip annotate --dataset DIR [--task T] [--source auto|marks|detector] [--output DIR]
                                             per-frame cycle labels for a recorded dataset
    cyclemanip mark-cycle [--port P]         press the cycle key of a running lerobot-record
    cyclemanip deploy --policy.path=P --robot.type=R [--task T --duration_s S --fps F]
                                             a trained policy in closed loop on a robot
    cyclemanip eval LEROBOT-EVAL-FLAGS...    lerobot-eval plus Suc/Cyc and per-episode cycle reports
    cyclemanip viz --dataset DIR --episode K | --policy CKPT --task T --seed S  [--save F.rrd]
    cyclemanip bench --tasks T1,T2 --methods M1,M2 --preset smoke|cpu|paper --out DIR
                                             CycleManip vs LeRobot's policies: results, plots, efficiency
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def _tasks() -> dict:
    from gym_cyclemanip.tasks import TASKS

    return TASKS


def _command_line(**values: str) -> str:
    """This command as typed; with `values` ({"--task": ...}) those flags' values replaced (or added): one dataset
    of a `generate --task a,b` run is made by the same command for its task, root and repo id alone."""
    from lerobot_cyclemanip.generate import with_flags

    return "cyclemanip " + " ".join(shlex.quote(a) for a in with_flags(sys.argv[1:], values))


def _generate(args) -> int:
    from contextlib import nullcontext

    from lerobot_cyclemanip.generate import GenerationPlan, generate, parse_cycles, parse_shard, worker_pool

    tasks = _tasks()
    # `all`, or several tasks separated by commas: one dataset per task, in ROOT/<task>, named REPO_ID_<task>
    several = None  # None: one task, written to ROOT itself
    if args.task == "all":
        several = sorted(tasks)
    elif "," in args.task:
        several = [t.strip() for t in args.task.split(",")]
    unknown = [t for t in (several or [args.task]) if t not in tasks]
    if unknown:
        raise SystemExit(f"error: unknown task{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                         "choose from: all, "
                         f"{', '.join(sorted(tasks))} (several: comma-separated)")
    if args.episodes < 1:
        raise SystemExit("error: --episodes must be at least 1")
    try:
        cycles = parse_cycles(args.cycles)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    try:
        shard = parse_shard(args.shard) if getattr(args, "shard", None) is not None else None
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    if shard is not None and args.push_to_hub:
        raise SystemExit("error: --push-to-hub pushes a whole dataset, not a shard: join the shards with "
                         "`cyclemanip merge`, then `cyclemanip push` the merged dataset")
    if args.noise_fraction is not None and not args.noise:
        raise SystemExit("error: --noise-fraction needs --noise SIGMA (the noise's std in rad, e.g. 0.02)")
    noise_fraction = (1.0 if args.noise_fraction is None else args.noise_fraction) if args.noise else 0.0
    base_root = Path(args.root) if args.root else Path("datasets") / args.repo_id.replace("/", "__")
    jobs = ([(t, base_root / t, f"{args.repo_id}_{t}") for t in several] if several
            else [(args.task, base_root, args.repo_id)])
    # several datasets share one pool of recording workers (their start-up, mostly imports, paid once)
    with worker_pool(min(args.workers, args.episodes)) if several else nullcontext() as pool:
        for task, root, repo_id in jobs:
            try:
                plan = GenerationPlan(task=task, episodes=args.episodes, cycles=cycles, repo_id=repo_id,
                                      seed=args.seed, image_size=args.image_size, n_points=args.n_points,
                                      state_only=args.state_only, cloud_only=getattr(args, "cloud_only", False),
                                      depth_noise=getattr(args, "depth_noise", False),
                                      robot_margin=getattr(args, "cloud_robot_margin", 0.01),
                                      noise_sigma=args.noise, noise_rho=args.noise_rho,
                                      noise_fraction=noise_fraction, hold_steps=args.hold_steps, shard=shard)
            except ValueError as err:
                raise SystemExit(f"error: {err}") from None
            try:
                command = (_command_line(**{"--task": task, "--root": str(root), "--repo-id": repo_id}) if several
                           else _command_line())
                generate(plan, root, workers=args.workers, overwrite=args.overwrite, command=command, pool=pool)
            except (FileExistsError, RuntimeError) as err:
                raise SystemExit(f"error: {err}") from None
            _print_stats(root)
            print(f"dataset written to {root} (card: {root / 'README.md'})\n")
            if args.push_to_hub:
                _push(argparse.Namespace(root=str(root), repo_id=repo_id, private=args.private))
    return 0


def _merge(args) -> int:
    from lerobot_cyclemanip.merge import MergeError, merge_shards

    try:
        root = merge_shards([Path(r) for r in args.shards], Path(args.root), args.repo_id, overwrite=args.overwrite)
    except (MergeError, FileExistsError) as err:
        raise SystemExit(f"error: {err}") from None
    _print_stats(root)
    print(f"merged {len(args.shards)} shards into {root} (card: {root / 'README.md'})")
    return 0


def _print_stats(root: Path) -> None:
    from lerobot_cyclemanip.cards import (
        cycle_statistics,
        format_statistics,
        load_generation_record,
    )

    record = load_generation_record(root)
    print(format_statistics(cycle_statistics(record["episodes"]), record["plan"]["task"]))
    if record.get("seconds"):
        n = len(record["episodes"])
        print(f"generated in {record['seconds']:.1f} s with {record['workers']} workers "
              f"({n / record['seconds']:.2f} episodes/s)" + {"state": ", state only", "cloud": ", cloud only"}.get(record.get("observations"), ", state only" if record.get("state_only") else ""))


def _stats(args) -> int:
    from lerobot_cyclemanip.cards import load_generation_record

    try:
        _print_stats(Path(args.root))
        if args.plot:
            from lerobot_cyclemanip.plots import plot_cycle_statistics

            print(f"plot written to {plot_cycle_statistics(load_generation_record(Path(args.root)), args.plot)}")
    except FileNotFoundError as err:
        raise SystemExit(f"error: {err}") from None
    return 0


def _push(args) -> int:
    from lerobot_cyclemanip.hub import HubPushError, push_dataset

    try:
        url = push_dataset(Path(args.root), args.repo_id, private=args.private)
    except (HubPushError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from None
    print(f"pushed to {url}")
    return 0


def _demo(args) -> int:
    """The README's main job: a small dataset of every task, generated and summarised, then a shipped
    trained policy in closed loop on a fresh seed (video, cycle report, rerun recording)."""
    import random

    from lerobot_cyclemanip.showcase import run_showcase

    # 128 px video and 256-point clouds: what the cloud policy is trained on is at this scale, and a 224 px,
    # 1024-point cloud (robot removal and farthest-point sampling over 50k pixels) costs 2-3x more per frame
    _generate(argparse.Namespace(
        task="all", episodes=args.episodes, cycles="1-8", root=str(Path(args.out) / "datasets"),
        repo_id="local/cyclemanip", workers=args.workers, seed=0, image_size=128, n_points=256, overwrite=True,
        push_to_hub=False, private=False, state_only=False, noise=0.0, noise_fraction=None, noise_rho=0.9,
        hold_steps=20))
    # A seed far from the bench's evaluation seeds (1000..) and unrelated to the dataset seeds.
    seed = args.policy_seed if args.policy_seed is not None else random.randrange(100_000, 1_000_000)
    try:
        run_showcase(args.policy_task, seed, Path(args.out))
    except (FileNotFoundError, RuntimeError) as err:
        raise SystemExit(f"error: {err}") from None
    return 0


def _list_tasks(_args) -> int:
    for name, cls in sorted(_tasks().items()):
        print(f"{name:18s} gym_cyclemanip/{cls.gym_id:22s} max {cls.max_episode_steps} steps; "
              f"counts {cls.counting_signal}")
    return 0


def _annotate(args) -> int:
    from lerobot_cyclemanip.annotate import AnnotationError, annotate, format_decisions

    try:
        decisions = annotate(Path(args.dataset), task=args.task, source=args.source,
                             output=Path(args.output) if args.output else None,
                             calibration=Path(args.calibration) if args.calibration else None)
    except (AnnotationError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from None
    print(format_decisions(decisions))
    print(f"cycle labels written to {args.output or args.dataset}")
    return 0


def _deploy(args) -> int:
    from lerobot_cyclemanip.deploy import main as deploy_main

    return deploy_main(args.rest)


def _mark_cycle(args) -> int:
    from lerobot_cyclemanip.teleoperators.cycle_key import send_mark

    send_mark(args.port)
    return 0


def _viz(args) -> int:
    from lerobot_cyclemanip import viz

    if bool(args.dataset) == bool(args.policy):
        raise SystemExit("error: give either --dataset DIR [--episode K] or --policy CKPT --task T [--seed S]")
    if args.dataset:
        frames = viz.dataset_episode(Path(args.dataset), args.episode, args.save)
    else:
        if args.task not in _tasks():
            raise SystemExit(f"error: --task must be one of {', '.join(sorted(_tasks()))}")
        frames = viz.evaluation_episode(Path(args.policy), args.task, args.seed, args.save, args.max_steps)
    print(f"logged {frames} frames" + (f" to {args.save}" if args.save else ""))
    return 0


def _bench_methods() -> tuple[str, ...]:
    from lerobot_cyclemanip.bench.presets import METHODS

    return METHODS


def _bench_presets() -> tuple[str, ...]:
    from lerobot_cyclemanip.bench.presets import PRESETS

    return tuple(PRESETS)


def _bench(args) -> int:
    from lerobot_cyclemanip.bench.run import run_bench

    split = lambda text: [x.strip() for x in text.split(",") if x.strip()]  # noqa: E731
    from lerobot_cyclemanip.bench.presets import ALL_TASKS

    tasks = list(ALL_TASKS) if args.tasks == "all" else split(args.tasks)
    run_bench(tasks, split(args.methods), args.preset, Path(args.out), args.device, args.extrapolate)
    return 0


def _export(args) -> int:
    from lerobot_cyclemanip.export import export_checkpoint

    try:
        out = export_checkpoint(Path(args.bench), args.task, args.method, Path(args.out), args.half, args.overwrite)
    except (FileNotFoundError, FileExistsError) as err:
        raise SystemExit(f"error: {err}") from None
    size = sum(f.stat().st_size for f in out.iterdir() if f.is_file()) / 1e6
    print(f"[export] {out} ({size:.1f} MB): --policy.path={out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cyclemanip", description="CycleManip for LeRobot",
                                epilog="cyclemanip eval takes lerobot-eval's flags: see `cyclemanip eval --help`")
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("generate", help="record expert demonstrations as a LeRobotDataset v3")
    g.add_argument("--task", required=True,
                   help="task name, e.g. bottle_shaking (see `cyclemanip tasks`); several, comma-separated, or "
                        "`all`: one dataset per task in ROOT/<task>, named REPO_ID_<task>")
    g.add_argument("--episodes", type=int, default=100)
    g.add_argument("--cycles", default="1-8", help="commanded counts, spread evenly: '1-8' or '3'")
    g.add_argument("--repo-id", required=True, help="ORG/NAME, also the Hub repo with --push-to-hub")
    g.add_argument("--root", help="output folder (default: datasets/ORG__NAME)")
    g.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--image-size", type=int, default=224)
    g.add_argument("--n-points", type=int, default=1024)
    g.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --root")
    g.add_argument("--state-only", action="store_true",
                   help="no rendering: no video and no point cloud, only joints, end-effector poses and "
                        "observation.environment_state (much faster, small on disk)")
    g.add_argument("--cloud-only", action="store_true",
                   help="what a robot with a depth camera has: the point cloud (--n-points from --image-size px "
                        "depth), joints and end-effector poses; no video and no observation.environment_state")
    g.add_argument("--depth-noise", action="store_true",
                   help="render the depth as a real RealSense-class camera gives it (noise growing with range, "
                        "missing pixels at edges, a calibration error per episode): clouds to train a policy "
                        "that runs on a real camera; the simulation itself is unchanged")
    g.add_argument("--cloud-robot-margin", type=float, default=0.01, metavar="M",
                   help="metres: cloud points this near the arms' kinematic model are removed as the arms' own "
                        "(default 0.01; 0.02 with --depth-noise, whose calibration error shifts the arms' points)")
    g.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                   help="noise-injected (DART) demonstrations: execute the expert's action plus "
                        "Ornstein-Uhlenbeck/AR(1) noise on the 12 arm joints, n_t = rho n_(t-1) + "
                        "SIGMA sqrt(1 - rho^2) eps_t, whose stationary std is SIGMA (rad; e.g. 0.02); off "
                        "once the expert's plan has finished. The recorded action is the clean expert "
                        "action; only episodes the evaluator accepts are kept. Default 0: no noise")
    g.add_argument("--noise-fraction", type=float, default=None, metavar="F",
                   help="with --noise: share of noisy episodes, spread evenly over the episodes and over "
                        "the counts N (default 1: all)")
    g.add_argument("--noise-rho", type=float, default=0.9, metavar="R",
                   help="with --noise: correlation of the noise from one 50 ms step to the next (default 0.9)")
    g.add_argument("--hold-steps", type=int, default=20,
                   help="still frames recorded after each episode's end, the expert holding its final "
                        "target (default 20 = 1 s)")
    g.add_argument("--shard", metavar="I/K",
                   help="write only part I of K (0 <= I < K): the episodes i with i mod K == I, each exactly as "
                        "the whole run writes it; join the K parts with `cyclemanip merge`")
    g.add_argument("--push-to-hub", action="store_true")
    g.add_argument("--private", action="store_true", help="with --push-to-hub: a private Hub repo")
    g.set_defaults(func=_generate)

    m = sub.add_parser("merge", help="join the shards of `generate --shard I/K` into one dataset, equal to the "
                                     "one the same generate command writes without --shard")
    m.add_argument("--root", required=True, help="output folder of the merged dataset")
    m.add_argument("--repo-id", required=True, help="ORG/NAME of the merged dataset")
    m.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --root")
    m.add_argument("shards", nargs="+", metavar="SHARD_ROOT", help="the K shard folders, in any order")
    m.set_defaults(func=_merge)

    s = sub.add_parser("stats", help="cycle statistics of a generated dataset")
    s.add_argument("--root", required=True)
    s.add_argument("--plot", help="also draw the cycle timeline of every episode into this PNG")
    s.set_defaults(func=_stats)

    u = sub.add_parser("push", help="push a generated dataset to the Hugging Face Hub")
    u.add_argument("--root", required=True)
    u.add_argument("--repo-id", required=True)
    u.add_argument("--private", action="store_true")
    u.set_defaults(func=_push)

    d = sub.add_parser("demo", help="generate a small dataset of every task and print its statistics "
                                    "(= generate --task all --episodes 16 --overwrite into OUT/datasets), then "
                                    "run a shipped trained policy on a fresh seed (video, report, rerun file)")
    d.add_argument("--out", default="outputs/demo")
    d.add_argument("--policy-task", default="bottle_shaking", help="whose shipped checkpoint to run")
    d.add_argument("--policy-seed", type=int, help="the episode's seed (default: a random fresh one)")
    d.add_argument("--episodes", type=int, default=16)
    d.add_argument("--workers", type=int, default=2)
    d.set_defaults(func=_demo)

    t = sub.add_parser("tasks", help="list the tasks")
    t.set_defaults(func=_list_tasks)

    a = sub.add_parser("annotate", help="add or repair per-frame cycle labels of a recorded dataset")
    a.add_argument("--dataset", "--root", dest="dataset", required=True, help="the dataset folder")
    a.add_argument("--task", help="count cycles on the end-effector trajectory as this task's detector does")
    a.add_argument("--source", default="auto", choices=("auto", "marks", "detector"),
                   help="auto: cycle-key marks, repaired from the trajectory where they disagree with it")
    a.add_argument("--output", help="write the annotated dataset here instead of replacing it")
    a.add_argument("--calibration", help="the depth camera's calibration file (intrinsics, pose in the robot base "
                                         "frame; docs/robots.md), kept with the dataset for training from depth")
    a.set_defaults(func=_annotate)

    y = sub.add_parser("deploy", help="run a trained policy in closed loop on a robot (LeRobot-style flags: "
                                      "--policy.path=... --robot.type=... --task=... --duration_s=... --fps=...)",
                       prefix_chars="+")  # every --flag goes on to LeRobot's parser untouched
    y.add_argument("rest", nargs="*")
    y.set_defaults(func=_deploy)

    # Listed for --help only: main() hands `cyclemanip eval ...` to evaluate.run_eval before parsing, since its
    # flags are lerobot-eval's (`cyclemanip eval --help` shows them).
    sub.add_parser("eval", add_help=False,
                   help="lerobot-eval plus the cycle metrics (Suc, Cyc) and per-episode cycle reports; takes "
                        "lerobot-eval's flags (cyclemanip eval --help)")

    b = sub.add_parser("bench", help="train and evaluate CycleManip and LeRobot's policies side by side")
    b.add_argument("--tasks", default="bottle_shaking,block_hammering",
                   help="comma-separated task names, or all (the eight)")
    b.add_argument("--methods", default=",".join(_bench_methods()), help="comma-separated methods")
    b.add_argument("--preset", default="cpu", help=" | ".join(_bench_presets()))
    b.add_argument("--out", required=True, help="results folder; rerunning with it resumes")
    b.add_argument("--device", default="cpu", help="torch device for training and evaluation")
    b.add_argument("--extrapolate", metavar="LO-HI",
                   help="also evaluate every trained policy at commanded counts outside the trained 1..8, e.g. "
                        "9-12 (tasks that cannot make that many cycles are refused)")
    b.set_defaults(func=_bench)

    x = sub.add_parser("export", help="copy a bench training's final checkpoint into a folder --policy.path "
                                      "takes, executed with the ensemble coefficient its validation chose")
    x.add_argument("--bench", required=True, help="the bench folder (cyclemanip bench --out)")
    x.add_argument("--task", required=True)
    x.add_argument("--method", default="cyclemanip")
    x.add_argument("--out", required=True, help="the new checkpoint folder")
    x.add_argument("--half", action="store_true", help="store the weights as float16 (half the size)")
    x.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    x.set_defaults(func=_export)

    v = sub.add_parser("viz", help="show a dataset episode or an evaluation episode in rerun")
    v.add_argument("--dataset", help="a dataset folder (with --episode)")
    v.add_argument("--episode", type=int, default=0)
    v.add_argument("--policy", help="a checkpoint's pretrained_model folder: run and show one evaluation episode")
    v.add_argument("--task", help="with --policy: the task name")
    v.add_argument("--seed", type=int, default=1000, help="with --policy: the episode's seed (N = 1 + seed mod 8)")
    v.add_argument("--max-steps", type=int, help="with --policy: stop the episode earlier")
    v.add_argument("--save", help="write a .rrd file instead of opening the viewer (headless)")
    v.set_defaults(func=_viz)

    k = sub.add_parser("mark-cycle", help="press the cycle key of a lerobot-record running on this machine")
    k.add_argument("--port", type=int, default=50555)
    k.set_defaults(func=_mark_cycle)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["eval"]:  # lerobot-eval's own flags pass through untouched
        from lerobot_cyclemanip.evaluate import run_eval

        return run_eval(argv[1:])
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
