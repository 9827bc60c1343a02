"""Blender imports the USD point cache with its colours: what Blender's own USD importer
(``bpy``, Blender as a Python module) makes of a cache, against the cache's samples.

    python scripts/blender_usd_check.py --blender-python PY [--scene S ...] [--frames N]
                                        [--keep DIR]
    PY scripts/blender_usd_check.py --check CACHE.usdc REFERENCE.json

The first form (the project's environment: particles and usd-core) makes a small cache
of each scene (by default two shipped ones: ``systems/portal.psys``, two coloured
emitters, births and deaths, so the point count changes every frame; and
``systems/campfire.psys``, emitters with looks: per-point widths, the looks' HDR
``displayColor`` and ``displayOpacity``, "add" and "over" groups), writes what the
cache itself holds, read with usd-core, to a JSON file beside it, and runs the second
form under ``PY``, a Python with ``bpy`` (PyPI's ``bpy`` needs CPython 3.11:
``python3.11 -m venv V && V/bin/pip install bpy``). The second form, run there, imports
the cache with ``bpy.ops.wm.usd_import`` into an empty scene and requires

1. one point-cloud object, and the scene's frame range the cache's;
2. at every frame, as many points as the cache's sample holds (births and deaths);
3. at the first, a middle and the last frame: ``position`` (the object's own space) the
   cache's ``points``, and in the world the stage's Y up turned to Blender's Z up;
   ``radius`` half the cache's ``widths`` (the constant one, or each point's own where
   the widths are per point); ``velocity`` its ``velocities``; and the colours: a
   colour attribute ``displayColor`` on the points holding the cache's
   ``primvars:displayColor`` flattened (an indexed primvar; alpha 1, HDR values kept
   past 1), and where the cache has it a float attribute ``displayOpacity`` holding
   ``primvars:displayOpacity``; the other primvars (``age``, ``emitter``,
   ``deathFrame``, ``id``) as attributes of their names. Floats within 1e-6 (relative
   to the largest value for HDR colours and velocities), integers exactly.

Notes (not failures): what Blender does not take from the stage (its frame rate).
Exit 0 when everything holds, 1 on a mismatch (each named: frame, attribute, largest
difference), 2 when the check cannot run (no bpy, the import failed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The shipped scenes caches are made from (emitter colours; emitter looks), and their
#: frames (a few seconds each).
SCENES = (REPO / "systems" / "portal.psys", REPO / "systems" / "campfire.psys")
FRAMES = 12
#: Largest difference allowed between float values Blender holds and the cache's.
TOLERANCE = 1e-6
#: The cache's prim (particles.sinks.usd.PRIM) and the Blender object it becomes.
PRIM = "/World/particles"
#: Primvars compared as attributes of the same name (those the cache has).
PRIMVARS = ("age", "emitter", "deathFrame", "id")


# -- the project's side: make the cache and say what it holds -----------------------------


def sample_frames(frames: list[int]) -> list[int]:
    """The first, a middle and the last frame (fewer when the cache has fewer)."""
    return sorted({frames[0], frames[len(frames) // 2], frames[-1]})


def reference(cache: Path) -> dict:
    """What ``cache`` holds, read with usd-core: the stage's metadata, the point count of
    every frame, and every compared attribute at :func:`sample_frames`."""
    import numpy as np
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(cache))
    points = UsdGeom.Points(stage.GetPrimAtPath(PRIM))
    frames = [int(t) for t in points.GetPointsAttr().GetTimeSamples()]
    primvars = UsdGeom.PrimvarsAPI(points)

    def array(value, dtype) -> list:
        return np.asarray(value if value is not None else [], dtype=dtype).tolist()

    out = {"start": stage.GetStartTimeCode(), "end": stage.GetEndTimeCode(),
           "fps": stage.GetFramesPerSecond(), "up": str(UsdGeom.GetStageUpAxis(stage)),
           "widths": array(points.GetWidthsAttr().Get(), np.float64),
           "widths_interpolation": str(points.GetWidthsInterpolation()),
           "widths_sampled": bool(points.GetWidthsAttr().GetTimeSamples()),
           "counts": {str(f): len(points.GetPointsAttr().Get(f)) for f in frames},
           "frames": {}}
    for f in sample_frames(frames):
        sample = {"points": array(points.GetPointsAttr().Get(f), np.float64),
                  "velocities": array(points.GetVelocitiesAttr().Get(f), np.float64),
                  "ids": array(points.GetIdsAttr().Get(f), np.int64)}
        if out["widths_sampled"]:
            sample["widths"] = array(points.GetWidthsAttr().Get(f), np.float64)
        color = points.GetDisplayColorPrimvar()
        if color and color.HasValue():
            sample["displayColor"] = array(color.ComputeFlattened(f), np.float64)
        opacity = points.GetDisplayOpacityPrimvar()
        if opacity and opacity.HasValue():
            sample["displayOpacity"] = array(opacity.ComputeFlattened(f), np.float64)
        for name in PRIMVARS:
            primvar = primvars.GetPrimvar(name)
            if primvar and primvar.HasValue():
                sample[name] = array(primvar.Get(f), np.float64)
        out["frames"][str(f)] = sample
    return out


def make_cache(folder: Path, scene: Path, frames: int) -> Path:
    cache = folder / "points.usdc"
    subprocess.run([sys.executable, "-m", "particles", "run", str(scene), "--frames",
                    str(frames), "--no-png", "--cache", str(cache), "--overwrite", "-q"],
                   check=True)
    return cache


def drive(args: argparse.Namespace) -> int:
    codes = []
    with tempfile.TemporaryDirectory(prefix="blender-usd-") as tmp:
        for scene in map(Path, args.scene or SCENES):
            folder = (Path(args.keep) if args.keep else Path(tmp)) / scene.stem
            folder.mkdir(parents=True, exist_ok=True)
            start = time.monotonic()
            cache = make_cache(folder, scene, args.frames)
            ref = folder / "reference.json"
            ref.write_text(json.dumps(reference(cache)))
            made = time.monotonic() - start
            print(f"cache: {cache.name} of {scene.name}, {args.frames} frames "
                  f"({cache.stat().st_size / 1e6:.2f} MB, {made:.1f} s)", flush=True)
            start = time.monotonic()
            code = subprocess.run([args.blender_python, __file__, "--check", str(cache),
                                   str(ref)]).returncode
            print(f"blender check: {time.monotonic() - start:.1f} s, exit {code}", flush=True)
            codes.append(code)
    return 2 if 2 in codes else max(codes)


# -- Blender's side (run under the bpy Python) ------------------------------------------


class Checks:
    def __init__(self) -> None:
        self.failures: list[str] = []

    def expect(self, ok: bool, what: str, detail: str = "") -> None:
        print(f"{'ok      ' if ok else 'MISMATCH'} {what}{': ' + detail if detail else ''}")
        if not ok:
            self.failures.append(what)


def attribute(data, name: str):
    """``name`` of a Blender point cloud as an (n, k) or (n,) float64 array and its type
    and domain (None when Blender made no such attribute)."""
    import numpy as np

    attr = data.attributes.get(name)
    if attr is None:
        return None, None, None
    width, key = {"FLOAT_VECTOR": (3, "vector"), "FLOAT_COLOR": (4, "color"),
                  "BYTE_COLOR": (4, "color"), "FLOAT": (1, "value"),
                  "INT": (1, "value")}.get(attr.data_type, (1, "value"))
    dtype = np.int32 if attr.data_type == "INT" else np.float32
    values = np.zeros(len(attr.data) * width, dtype)
    attr.data.foreach_get(key, values)
    values = values.astype(np.float64)
    return (values.reshape(-1, width) if width > 1 else values), attr.data_type, attr.domain


def check(cache: Path, ref_path: Path) -> int:
    try:
        import bpy
        import numpy as np
    except ImportError as exc:
        print(f"blender_usd_check: {exc}: run --check under a Python with bpy "
              f"(python3.11 -m venv V && V/bin/pip install bpy)", file=sys.stderr)
        return 2
    ref = json.loads(ref_path.read_text())
    print(f"Blender {bpy.app.version_string}, {cache.name}")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if bpy.ops.wm.usd_import(filepath=str(cache)) != {"FINISHED"}:
        print(f"blender_usd_check: Blender could not import {cache}", file=sys.stderr)
        return 2
    checks = Checks()
    clouds = [o for o in bpy.data.objects if o.type == "POINTCLOUD"]
    checks.expect(len(clouds) == 1, "one point cloud object",
                  f"{[(o.name, o.type) for o in bpy.data.objects]}")
    if len(clouds) != 1:
        return 1
    cloud = clouds[0]
    scene = bpy.context.scene
    checks.expect((scene.frame_start, scene.frame_end) == (int(ref["start"]),
                                                           int(ref["end"])),
                  "the scene's frame range is the cache's",
                  f"{scene.frame_start}-{scene.frame_end}, cache {ref['start']:g}-"
                  f"{ref['end']:g}")

    def evaluated(frame: int):
        scene.frame_set(frame)
        return cloud.evaluated_get(bpy.context.evaluated_depsgraph_get())

    wrong = []
    for frame, count in ref["counts"].items():
        n = len(evaluated(int(frame)).data.points)
        if n != count:
            wrong.append(f"frame {frame}: {n}, the cache {count}")
    checks.expect(not wrong, f"points at each of the {len(ref['counts'])} frames",
                  "; ".join(wrong) if wrong else
                  f"{min(ref['counts'].values())} to {max(ref['counts'].values())}")

    def close(name: str, ours, theirs, tol: float = TOLERANCE, exact: bool = False) -> None:
        theirs = np.asarray(theirs, np.float64)
        if ours is None:
            checks.expect(False, name, "Blender made no such attribute")
            return
        if ours.shape != theirs.shape:
            checks.expect(False, name, f"shape {ours.shape}, the cache's {theirs.shape}")
            return
        diff = float(np.abs(ours - theirs).max()) if ours.size else 0.0
        checks.expect(diff == 0 if exact else diff <= tol, name,
                      f"largest difference {diff:.3g}" + ("" if exact else f" (<= {tol:g})"))

    radius = ref["widths"][0] / 2 if len(ref["widths"]) == 1 else None
    for frame, sample in ref["frames"].items():
        ob = evaluated(int(frame))
        data = ob.data
        at = f"frame {frame}"
        position, _, _ = attribute(data, "position")
        points = np.asarray(sample["points"], np.float64).reshape(-1, 3)
        close(f"{at}: position = points ({len(points)})", position, points)
        if ref["up"] == "Y" and position is not None:
            # Blender is Z up: the world sees the cache's (x, y, z) as (x, -z, y).
            matrix = np.array(ob.matrix_world, np.float64)
            world = position @ matrix[:3, :3].T + matrix[:3, 3]
            close(f"{at}: world position = the Y-up points turned Z up", world,
                  np.stack([points[:, 0], -points[:, 2], points[:, 1]], axis=1))
        if "widths" in sample:  # time-sampled: per point (or one a frame)
            ours, _, _ = attribute(data, "radius")
            widths = np.asarray(sample["widths"], np.float64)
            per_point = ref["widths_interpolation"] == "vertex"
            close(f"{at}: radius = widths / 2 " + ("per point" if per_point else
                                                  f"= {widths[0] / 2:g}"),
                  ours, widths / 2 if per_point else np.full(len(points), widths[0] / 2),
                  tol=1e-7)
        elif radius is not None:
            ours, _, _ = attribute(data, "radius")
            close(f"{at}: radius = widths / 2 = {radius:g}", ours,
                  np.full(len(points), radius), tol=1e-7)
        ours, _, _ = attribute(data, "velocity")
        velocities = np.asarray(sample["velocities"], np.float64).reshape(-1, 3)
        scale = max(float(np.abs(velocities).max()) if velocities.size else 0.0, 1.0)
        close(f"{at}: velocity = velocities", ours, velocities, tol=TOLERANCE * scale)
        if "displayColor" in sample:
            ours, kind, domain = attribute(data, "displayColor")
            checks.expect(kind == "FLOAT_COLOR" and domain == "POINT",
                          f"{at}: displayColor is a colour attribute of the points",
                          f"{kind} on {domain}")
            colors = np.asarray(sample["displayColor"], np.float64).reshape(-1, 3)
            peak = max(float(colors.max()) if colors.size else 0.0, 1.0)  # HDR
            close(f"{at}: displayColor RGB = primvars:displayColor (peak {peak:g})",
                  None if ours is None else ours[:, :3], colors, tol=TOLERANCE * peak)
            if ours is not None:
                close(f"{at}: displayColor alpha = 1", ours[:, 3], np.ones(len(ours)))
        if "displayOpacity" in sample:
            ours, kind, domain = attribute(data, "displayOpacity")
            checks.expect(kind == "FLOAT" and domain == "POINT",
                          f"{at}: displayOpacity is a float attribute of the points",
                          f"{kind} on {domain}")
            close(f"{at}: displayOpacity = primvars:displayOpacity", ours,
                  sample["displayOpacity"])
        for name in PRIMVARS:
            if name in sample:
                ours, kind, _ = attribute(data, name)
                close(f"{at}: {name} = primvars:{name}", ours, sample[name],
                      exact=kind == "INT")
        # Blender's point identity (Geometry Nodes' ID): the cache's ids, which
        # Blender's importer reads only from the id primvar.
        ids = np.asarray(sample["ids"], np.int64).astype(np.int32).astype(np.float64)
        close(f"{at}: id = ids (as 32-bit integers)", attribute(data, "id")[0], ids,
              exact=True)
    fps = scene.render.fps / scene.render.fps_base
    if abs(fps - ref["fps"]) > 1e-9:
        print(f"note     Blender keeps its scene's {fps:g} fps, the cache's is "
              f"{ref['fps']:g}: set the scene's frame rate to it for playback and "
              f"velocity motion blur")
    if checks.failures:
        print(f"blender_usd_check: {len(checks.failures)} mismatch(es) between Blender's "
              f"import of {cache} and the cache: {'; '.join(checks.failures)}",
              file=sys.stderr)
        return 1
    print("Blender imports the cache with its points, colours, opacities, widths and "
          "velocities")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", nargs=2, metavar=("CACHE", "REFERENCE"),
                        help="(under the bpy Python) import CACHE and compare")
    parser.add_argument("--blender-python", default=os.environ.get("BLENDER_PYTHON"),
                        help="a Python with bpy (default: $BLENDER_PYTHON)")
    parser.add_argument("--scene", action="append",
                        help="a scene to cache and check (repeatable; default: portal "
                             "and campfire)")
    parser.add_argument("--frames", type=int, default=FRAMES, help="frames to cache")
    parser.add_argument("--keep", metavar="DIR", help="write the cache and JSON here")
    args = parser.parse_args(argv)
    if args.check:
        return check(Path(args.check[0]), Path(args.check[1]))
    if not args.blender_python:
        parser.error("--blender-python (or $BLENDER_PYTHON) is needed to run the check")
    return drive(args)


if __name__ == "__main__":
    sys.exit(main())
