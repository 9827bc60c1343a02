"""``particles-sim``: run, plan and list devices. Subcommands import their work lazily.

Every error is one paragraph on stderr, at most :data:`MESSAGE_LIMIT` characters, and an
exit code: 2 for a bad scene, bad options or outputs refused before anything is
simulated, 1 for a failure during the run (a device error, a full disk), 130 for SIGINT
(Ctrl-C) and 143 for SIGTERM, each of which stops a run at a frame boundary with one
line saying what is on disk (docs/robustness.md). No traceback is shown for any of them,
nor for any other exception: the last resort in :func:`_main` says it in one paragraph
(exit code 1) with a request to report it.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence

#: The longest error message printed; a longer one keeps its start and end.
MESSAGE_LIMIT = 2000
#: The signals that stop a run at a frame boundary (exit code 128 + the signal).
STOP_SIGNALS = ("SIGINT", "SIGTERM")


def _whole_number(least: int):
    """An argparse type: a whole number of at least ``least``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}"
                                             ) from None
        if value < least:
            raise argparse.ArgumentTypeError(f"expected at least {least}, got {value}")
        return value

    return parse


_positive_int = _whole_number(1)
_frames_or_zero = _whole_number(0)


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
                          "still written); --no-png with no other output is refused "
                          "without it")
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
    run.add_argument("--frames", "-n", type=_positive_int, default=None,
                     help="frames to simulate (default 120; with --resume, the interrupted "
                          "run's)")
    _add_outputs(run)
    keep = run.add_argument_group("checkpoints", "resuming an interrupted run "
                                                 "(docs/robustness.md)")
    keep.add_argument("--resume", action="store_true",
                      help="continue the interrupted run whose checkpoint is in the output "
                           "folder, from its last checkpoint; the frames end as an "
                           "uninterrupted run's would")
    keep.add_argument("--checkpoint-every", type=_frames_or_zero, default=None, metavar="N",
                      help="save the run's state every N frames (default 10; 0: never), also "
                           "at Ctrl-C and at the end")
    keep.add_argument("--checkpoint", metavar="FILE",
                      help="where the checkpoint is (default: "
                           ".particles-sim.checkpoint.npz in the frame folder, else the PLY "
                           "cache's)")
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
    from types import SimpleNamespace

    from particles.checkpoint import checkpointer_for
    from particles.checkpoint import read as read_checkpoint
    from particles.frames import check_outputs
    from particles.scene import load
    from particles.simulation import Simulation
    from particles.sinks.outputs import build_sinks
    from particles.stopping import stop_point

    # stop_point(): a signal is acted on between the steps too, even one whose exception
    # Python dropped (raised inside a callback of the import system, say).
    stop_point()
    system = load(args.scene)
    if args.preview:
        from dataclasses import replace

        system = replace(system, render=replace(system.render, mode="preview",
                                                method="auto"))
    outputs = _run_outputs(args)
    sinks = build_sinks(**{k: v for k, v in outputs.items()
                           if k not in ("checkpoint", "checkpoint_every")})
    from particles.scene.limits import MAX_FRAMES, whole_count

    frames = whole_count(args.frames or 120, "--frames", 1, MAX_FRAMES)
    first = 1
    keeper = checkpointer_for(sinks, args.checkpoint, args.checkpoint_every,
                              resume=args.resume, overwrite=args.overwrite)
    if keeper is not None and args.resume:
        # What the interrupted run was asked for, unless --frames says otherwise, and
        # where it stopped (its metadata only: the run reads it whole, and checks it).
        saved = read_checkpoint(keeper.path, arrays=False)
        frames = args.frames or saved.meta.get("last") or frames
        first = saved.frame + 1
    # Refused now, before the device is set up: bad choices, missing extras, outputs
    # that are taken or cannot be written (checked again, under the folders' locks, by
    # the run itself).
    check_outputs(SimpleNamespace(system=system, frame=first - 1), sinks, first,
                  max(first, frames), keeper)
    stop_point()
    sim = Simulation(system, device=args.device, seed=args.seed)
    stop_point()
    progress = not args.quiet and sys.stderr.isatty()
    summary = sim.write(frames, sinks, keeper, resume=args.resume, progress=progress)
    from particles.messages import printable

    line = f"{summary.line()} on {sim.device_name}"  # it names the outputs' paths
    if not sinks:
        line += " (--no-output: simulated only, nothing written)"
    print(printable(line))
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
    if not (frames or args.no_output or args.video or args.cache or args.energy_log):
        # A run that writes nothing would simulate the whole shot for no result; a run
        # that means it (to time the simulation) says so with --no-output.
        raise SceneError("--no-png with no --video, --cache or --energy-log writes nothing; "
                         "expected one of them, or --no-output to simulate only.",
                         value="--no-png",
                         expected="--video, --cache, --energy-log or --no-output")
    out = Path(args.out or Path("out") / Path(args.scene).stem) if frames else None
    clash("--resume", args.resume, {"--overwrite": args.overwrite},
          "--resume continues an interrupted run's outputs, --overwrite starts them again")
    return {"out": out, "format": args.format or "png8", "video": args.video,
            "fps": args.fps, "cache": args.cache, "cache_format": args.cache_format,
            "overwrite": args.overwrite, "energy_log": args.energy_log,
            "resume": args.resume, "checkpoint": args.checkpoint,
            "checkpoint_every": args.checkpoint_every}


def _cmd_plan(args: argparse.Namespace) -> int:
    from particles.engine.build import plan_frame
    from particles.runtime import Runtime
    from particles.scene import load

    system = load(args.scene)
    # The plan of a run on the device the run would use: its layout choices differ, and
    # follow its vector probe (particles.runtime.health).
    plan = plan_frame(system, Runtime(args.device).traits)
    print(plan.to_json() if args.json else plan.describe())
    return 0


def _cmd_devices(args: argparse.Namespace) -> int:
    import warnings

    from particles.runtime import Runtime, describe_devices
    from particles.runtime.device import all_devices, select_device

    try:
        default = select_device()
    except Exception:  # listing must work even when no default can be chosen
        default = None
    entries = {f"{pi}:{di}": device for pi, di, _, device in all_devices()}
    for d in describe_devices():
        device = entries.get(d.index)
        mark = "*" if default is not None and device == default else " "
        print(f"{mark} {d.index}  {d.name}  [{d.platform}]  {d.kind}, {d.compute_units} compute "
              f"units, {d.global_mem_bytes / 2**30:.1f} GiB, fp64 {'yes' if d.fp64 else 'no'}")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the line below says it
                runtime = Runtime(device)
            print(f"       {_device_checks(runtime)}")
        except Exception as exc:  # one broken driver must not hide the others
            print(f"       cannot be checked: {' '.join(str(exc).split())[:300]}")
    print("(* default device)")
    return 0


def _device_checks(runtime) -> str:
    """The driver, its compiler and the vector layouts the device's probe allows."""
    from particles.render.exact import choose_layout
    from particles.runtime.tuning import lane_width, pair_layout
    from particles.scene.model import Render

    t = runtime.traits
    compiler = f", compiler {t.compiler}" if t.compiler else ""
    limit = ("vectors of every width checked" if t.vector_bits is None
             else f"vectors limited to {t.vector_bits} bits by its probe")
    pixels = choose_layout(Render(), t)[1]
    layouts = []
    for double in ((False, True) if t.fp64 else (False,)):
        pair = pair_layout(t, double)
        pairs = (f"pairs {pair.vector_width} x {pair.vectors}" if pair.variant == 1
                 else f"pairs tiled by {pair.tile}" if pair.variant == 2 else "pairs scalar")
        layouts.append(f"{'float64' if double else 'float32'}: lanes {lane_width(t, double)}, "
                       f"{pairs}")
    return (f"driver {t.driver}{compiler}; {limit}; {'; '.join(layouts)}; "
            f"pixels {pixels} per work item")


#: Subcommands living in their own module ``particles.<name>`` with configure()/main().
TOOLS = {
    "bench": "reproduce the paper's figure 7 on every OpenCL device, beside NumPy and C",
    "accuracy": "measure what accuracy costs in time across integrators, steps and precisions",
    "curves": "draw every curve of a scene against frames (one panel per animated value)",
    "render": "render a point cache's frames with a scene's current look, without simulating",
}

COMMANDS = {"run": _cmd_run, "plan": _cmd_plan, "devices": _cmd_devices}


def _command(name: str):
    if name in COMMANDS:
        return COMMANDS[name]
    return importlib.import_module(f"particles.tools.{name}").main


def _paragraph(text: object) -> str:
    """``text`` as one paragraph (its lines joined) of at most :data:`MESSAGE_LIMIT`
    characters, the middle of a longer one left out, with no control character left
    (:func:`particles.messages.printable`: a path that reached the message unshown, with
    an escape sequence in its name, cannot recolour or clear the terminal)."""
    from particles.messages import printable

    one = printable(" ".join(str(text).split()))
    if len(one) <= MESSAGE_LIMIT:
        return one
    tail = MESSAGE_LIMIT // 4
    cut = len(one) - (MESSAGE_LIMIT - tail - 40) - tail
    return f"{one[:MESSAGE_LIMIT - tail - 40]} [... {cut} characters left out ...] {one[-tail:]}"


def _say(text: object) -> None:
    print(f"particles-sim: {_paragraph(text)}", file=sys.stderr)


def _os_message(exc: OSError) -> str:
    """An OSError no part of the package turned into a message: the path and why."""
    name = errno.errorcode.get(exc.errno) if exc.errno is not None else None
    why = exc.strerror or str(exc) or type(exc).__name__
    why = f"{why} ({name})" if name and name not in why else why
    from particles.messages import shown

    where = shown(exc.filename) if exc.filename is not None else None
    return f"{where}: {why}." if where is not None else f"{why}."


#: The command being run (for the message of an interrupt).
_running: list[str] = []


def _catch_signals() -> dict:
    """SIGINT and SIGTERM raise :class:`~particles.errors.Interrupted` (a
    KeyboardInterrupt), held by a run until its frame in hand is written
    (:func:`particles.stopping.request_stop`); the handlers they had, to restore. A signal
    ignored (a job started with SIGINT ignored) stays ignored. Only in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    from particles.errors import Interrupted
    from particles.stopping import request_stop  # before: no import in a signal handler

    def stop(signum, frame) -> None:
        request_stop(Interrupted(signum))

    # Raised where Python can only print it (a weakref callback of the import system),
    # the stop is kept by request_stop and acted on at the next stop point: not printed.
    unraisable = sys.unraisablehook

    def quiet(info) -> None:
        if not isinstance(info.exc_value, Interrupted):
            unraisable(info)

    sys.unraisablehook = quiet

    previous: dict[int, object] = {"unraisablehook": unraisable}
    for name in STOP_SIGNALS:
        number = getattr(signal, name, None)
        if number is None:
            continue
        try:
            if signal.getsignal(number) is signal.SIG_IGN:
                continue
            previous[number] = signal.signal(number, stop)
        except (OSError, ValueError):
            pass
    return previous


def _restore_signals(previous: dict, ignore: bool = False) -> None:
    for number, handler in previous.items():
        if number == "unraisablehook":
            if not ignore:
                sys.unraisablehook = handler
            continue
        try:
            signal.signal(number, signal.SIG_IGN if ignore else handler)
        except (OSError, TypeError, ValueError):
            pass


def _interrupted(exc: KeyboardInterrupt) -> int:
    from particles.errors import Interrupted

    if not isinstance(exc, Interrupted):
        exc = Interrupted(signal.SIGINT)
    if exc.frame is None and not exc.written and _running[-1:] != ["run"]:
        _say("interrupted")  # not a run, or one whose command line was not read yet
    else:
        _say(exc)
    return exc.exit_code


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    _running[:] = [w for w in words[:1] if w in COMMANDS or w in TOOLS]
    try:
        from particles.stopping import reset_stop, stop_requested

        reset_stop()
        previous = _catch_signals()
    except KeyboardInterrupt as exc:  # before the handlers were in place
        return _interrupted(exc)
    try:
        code = _main(argv)
        stop = stop_requested()  # one whose exception Python dropped (in a callback)
        return code if stop is None else _interrupted(stop)
    except KeyboardInterrupt as exc:  # SIGINT or SIGTERM: what is on disk, in one line
        _restore_signals(previous, ignore=True)  # no second report
        return _interrupted(exc)
    finally:
        _restore_signals(previous)
        reset_stop()
        _running.clear()


def _notes() -> None:
    """The engine's warnings as one line each (``particles-sim: note: ...``), not
    Python's two lines with a file name and a source line."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        _say(f"note: {message}")

    warnings.showwarning = show


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except Exception as exc:  # a tool's parser that fails to build: still no traceback
        return _unexpected(exc)
    _notes()
    from particles.errors import OptionalDependencyError, ParticlesError, SceneError

    _running[:] = [args.command]
    try:
        return _command(args.command)(args)
    except (SceneError, OptionalDependencyError) as exc:
        _say(f"error: {exc}")
        return 2
    except ParticlesError as exc:
        _say(f"error: {exc}")
        return 1
    except BrokenPipeError:
        # The reader went away (`particles-sim plan X | head -1`): stop quietly, as a
        # tool killed by SIGPIPE does; Python would otherwise complain at exit while
        # flushing stdout.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:  # a system call no part of the package expected to fail
        _say(f"error: {_os_message(exc)}")
        return 1
    except Exception as exc:  # the last resort: a bug, said in one paragraph
        return _unexpected(exc)


def _unexpected(exc: Exception) -> int:
    """An exception that is not the package's own error (a bug, or a failure nothing
    foresaw: MemoryError, RecursionError) as one paragraph and exit code 1, never a
    traceback; KeyboardInterrupt and SystemExit are not Exceptions and pass by."""
    words = str(exc)
    detail = f"{type(exc).__name__}: {words}" if words else type(exc).__name__
    _say(f"error: unexpected error ({detail}). This is a bug of particles-sim, or a failure "
         f"it did not foresee: please report it with the command line you ran and the "
         f"output of `particles-sim --version`.")
    return 1


if __name__ == "__main__":
    sys.exit(main())
