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


def build_parser() -> argparse.ArgumentParser:
    from particles import __version__

    parser = argparse.ArgumentParser(
        prog="particles-sim",
        description="Simulate and render .psys particle systems with OpenCL.",
    )
    parser.add_argument("--version", action="version", version=f"particles-sim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="simulate a scene and write one PNG per frame")
    run.add_argument("scene", help="the .psys file")
    run.add_argument("--frames", "-n", type=_positive_int, default=120,
                     help="frames to simulate (default 120)")
    run.add_argument("-o", "--out", metavar="DIR",
                     help="folder for frame_0001.png ... (default: out/<scene name>)")
    run.add_argument("--no-output", action="store_true",
                     help="simulate only: render and write nothing")
    run.add_argument("--overwrite", action="store_true",
                     help="replace what an earlier run left (the folder then holds exactly "
                          "this run's frames; an existing energy log is replaced)")
    run.add_argument("--seed", type=_seed, help="override the scene's seed")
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
    from pathlib import Path

    from particles.scene import load
    from particles.simulation import Simulation

    system = load(args.scene)
    out = None if args.no_output else Path(args.out or Path("out") / Path(args.scene).stem)
    sim = Simulation(system, device=args.device, seed=args.seed)
    progress = not args.quiet and sys.stderr.isatty()
    summary = sim.run(args.frames, out, progress=progress, overwrite=args.overwrite,
                      energy_log=args.energy_log)
    print(f"{summary.line()} on {sim.device_name}")
    return 0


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
