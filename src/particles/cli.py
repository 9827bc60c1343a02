"""``particles-sim``: run, plan and list devices. Subcommands import their work lazily."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"expected 0 <= seed < 2**63, got {value}")
    return value


def _add_device(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", metavar="DEV",
                   help="OpenCL device: a name substring or 'platform:device' index "
                        "(default: PYOPENCL_CTX, else the PoCL CPU device)")


def _positive_float(text: str) -> float:
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def _add_outputs(run: argparse.ArgumentParser) -> None:
    """``run``'s output options (docs/outputs.md), their choices from the registries of
    particles.sinks.outputs."""
    from particles.sinks.outputs import CACHE_FORMATS, CONTAINERS, FORMATS

    out = run.add_argument_group("outputs", "what the run writes (docs/outputs.md)")
    out.add_argument("-o", "--out", metavar="DIR",
                     help="folder for frame_0001.png ... (default: out/<scene name>)")
    out.add_argument("--format", choices=list(FORMATS), default=None,
                     help="the frame files: 8-bit PNG (png8, the default), 16-bit PNG "
                          "(png16) or linear float OpenEXR with depth (exr; exr extra)")
    out.add_argument("--no-png", action="store_true",
                     help="write no frame files (of any --format): only --video, --cache or "
                          "--energy-log")
    out.add_argument("--video", metavar="FILE",
                     help=f"encode the frames into one video ({', '.join(CONTAINERS)}; video "
                          f"extra) during the run")
    out.add_argument("--fps", type=_positive_float, default=24.0,
                     help="frames per second of the video and of a USD cache's time codes "
                          "(default 24)")
    out.add_argument("--cache", metavar="PATH",
                     help="every particle of every frame: one USD file (.usd, .usdc, .usda; "
                          "usd extra) or a folder of PLY files (ply extra)")
    out.add_argument("--cache-format", choices=list(CACHE_FORMATS),
                     help="the cache's format (default: usd for a .usd/.usdc/.usda path, "
                          "ply for a folder)")
    out.add_argument("--no-output", action="store_true",
                     help="simulate only: no frames, video or cache (an --energy-log is "
                          "still written)")
    out.add_argument("--overwrite", action="store_true",
                     help="replace what an earlier run left (the folders then hold exactly "
                          "this run's frames; an existing video, cache or energy log is "
                          "replaced)")


def build_parser() -> argparse.ArgumentParser:
    from particles import __version__

    parser = argparse.ArgumentParser(
        prog="particles-sim",
        description="Simulate and render .psys particle systems with OpenCL.",
    )
    parser.add_argument("--version", action="version", version=f"particles-sim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="simulate a scene and write its frames, a video or a "
                                       "point cache")
    run.add_argument("scene", help="the .psys file")
    run.add_argument("--frames", "-n", type=_positive_int, default=120,
                     help="frames to simulate (default 120)")
    _add_outputs(run)
    run.add_argument("--seed", type=_seed, help="override the scene's seed")
    run.add_argument("--preview", action="store_true",
                     help="draw each particle as one red dot of 2 x 2 pixels (render.mode "
                          "preview): the paper's quick look, at a cost in proportion to the "
                          "particles")
    run.add_argument("--energy-log", metavar="CSV",
                     help="write energies and angular momentum after every frame to CSV")
    run.add_argument("--quiet", "-q", action="store_true",
                     help="no progress bar (there is none either when stderr is not a terminal)")
    _add_device(run)

    plan = sub.add_parser("plan", help="show what a scene compiles, launches and transfers")
    plan.add_argument("scene", help="the .psys file")
    plan.add_argument("--json", action="store_true", help="print the plan as JSON")
    _add_device(plan)

    sub.add_parser("devices", help="list the OpenCL devices")

    # Tools with many options define them in their own module (imported only to build
    # their parser, so a module must stay import-light: no OpenCL at import time).
    for name, help_text in TOOLS.items():
        module = importlib.import_module(f"particles.tools.{name}")
        module.configure(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def _cmd_run(args: argparse.Namespace) -> int:
    from particles.scene import load
    from particles.simulation import Simulation
    from particles.sinks.outputs import build_sinks

    system = load(args.scene)
    if args.preview:
        from dataclasses import replace

        system = replace(system, render=replace(system.render, mode="preview",
                                                method="auto"))
    outputs = _run_outputs(args)
    # Refused now, before the device is set up: bad choices, missing extras.
    build_sinks(**outputs)
    sim = Simulation(system, device=args.device, seed=args.seed)
    progress = not args.quiet and sys.stderr.isatty()
    summary = sim.run(args.frames, **outputs, progress=progress)
    print(f"{summary.line()} on {sim.device_name}")
    return 0


def _run_outputs(args: argparse.Namespace) -> dict:
    """``run``'s output options as the keywords of Simulation.run."""
    from pathlib import Path

    from particles.errors import SceneError

    def clash(option: str, given: bool, others: dict[str, bool], hint: str) -> None:
        if given:
            for name, present in others.items():
                if present:
                    raise SceneError(f"{option} and {name} contradict each other: {hint}.",
                                     value=name, expected=f"no {name} with {option}")

    clash("--no-output", args.no_output,
          {"--video": args.video is not None, "--cache": args.cache is not None,
           "--no-png": args.no_png, "--format": args.format is not None},
          "--no-output writes no frames, video or cache (use --no-png to write only a "
          "video or a cache)")
    clash("--no-png", args.no_png,
          {"-o": args.out is not None, "--format": args.format is not None},
          "--no-png writes no frame files")
    frames = not (args.no_output or args.no_png)
    out = Path(args.out or Path("out") / Path(args.scene).stem) if frames else None
    return {"out": out, "format": args.format or "png8", "video": args.video,
            "fps": args.fps, "cache": args.cache, "cache_format": args.cache_format,
            "overwrite": args.overwrite, "energy_log": args.energy_log}


def _cmd_plan(args: argparse.Namespace) -> int:
    from particles.plan import plan_frame
    from particles.runtime.device import select_device
    from particles.runtime.traits import DeviceTraits
    from particles.scene import load

    system = load(args.scene)
    # The plan of a run on the device the run would use (its layout choices differ).
    plan = plan_frame(system, DeviceTraits.of(select_device(args.device)))
    print(plan.to_json() if args.json else plan.describe())
    return 0


def _cmd_devices(args: argparse.Namespace) -> int:
    from particles.runtime import describe_devices
    from particles.runtime.device import select_device

    try:
        default = select_device()
    except Exception:  # listing must work even when no default can be chosen
        default = None
    for d in describe_devices():
        mark = "*" if default is not None and d.name == default.name.strip() else " "
        print(f"{mark} {d.index}  {d.name}  [{d.platform}]  {d.kind}, {d.compute_units} compute "
              f"units, {d.global_mem_bytes / 2**30:.1f} GiB, fp64 {'yes' if d.fp64 else 'no'}")
    print("(* default device)")
    return 0


#: Subcommands living in their own module ``particles.<name>`` with configure()/main().
TOOLS = {
    "bench": "reproduce the paper's figure 7 on every OpenCL device, beside NumPy and C",
    "accuracy": "measure what accuracy costs in time across integrators, steps and precisions",
    "curves": "draw every curve of a scene against frames (one panel per animated value)",
}

COMMANDS = {"run": _cmd_run, "plan": _cmd_plan, "devices": _cmd_devices}


def _command(name: str):
    if name in COMMANDS:
        return COMMANDS[name]
    return importlib.import_module(f"particles.tools.{name}").main


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from particles.errors import OptionalDependencyError, ParticlesError, SceneError

    try:
        return _command(args.command)(args)
    except (SceneError, OptionalDependencyError) as exc:
        print(f"particles-sim: error: {exc}", file=sys.stderr)
        return 2
    except ParticlesError as exc:
        print(f"particles-sim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("particles-sim: interrupted; frames written so far are complete", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`particles-sim plan X | head -1`): stop quietly, as a
        # tool killed by SIGPIPE does; Python would otherwise complain at exit while
        # flushing stdout.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
