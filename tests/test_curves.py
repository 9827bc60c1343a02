"""Curves: each interpolation against an independent NumPy implementation on fresh random
keys (at keys, between them and outside), their bounds, their files and their errors,
and animated values in a run: a force follows its curve substep by substep, an exposure
scales the frame."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import particles
from particles.cli import main as cli_main
from particles.params import pack
from particles.scene import loads
from particles.scene.curves import Curve, CurveKey, evaluated
from particles.scene.model import (
    Emitter,
    ExplicitParticle,
    Force,
    InitialParticles,
    Integration,
    Render,
    System,
)
from particles.simulation import Simulation

# -- independent references ------------------------------------------------------------


def random_keys(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    frames = np.cumsum(rng.uniform(0.5, 10.0, n)) - rng.uniform(0, 5)
    return frames, rng.normal(0, 3, n)


def probe_frames(rng, frames: np.ndarray) -> np.ndarray:
    """At every key, between keys, and before and after all of them."""
    inside = rng.uniform(frames[0], frames[-1], 200)
    return np.concatenate([frames, inside, [frames[0] - 7.5, frames[-1] + 3.25]])


def ref_step(f, v, t):
    out = []
    for x in t:
        i = max([k for k in range(len(f)) if f[k] <= x], default=0)
        out.append(v[i])
    return np.array(out)


def ref_linear(f, v, t):
    out = []
    for x in t:
        if x <= f[0]:
            out.append(v[0])
        elif x >= f[-1]:
            out.append(v[-1])
        else:
            k = max(i for i in range(len(f) - 1) if f[i] <= x)
            w = (x - f[k]) / (f[k + 1] - f[k])
            out.append(v[k] * (1 - w) + v[k + 1] * w)
    return np.array(out)


def ref_slopes(f, v):
    """The slope of the parabola through each inner key and its neighbours (derivative
    of the Lagrange quadratic); an end key's is its segment's secant."""
    m = np.empty(len(f))
    m[0] = (v[1] - v[0]) / (f[1] - f[0])
    m[-1] = (v[-1] - v[-2]) / (f[-1] - f[-2])
    for i in range(1, len(f) - 1):
        coeffs = np.polyfit(f[i - 1:i + 2], v[i - 1:i + 2], 2)
        m[i] = 2 * coeffs[0] * f[i] + coeffs[1]
    return m


def ref_smooth(f, v, t):
    m = ref_slopes(f, v)
    out = []
    for x in t:
        x = min(max(x, f[0]), f[-1])
        k = min(max(i for i in range(len(f)) if f[i] <= x), len(f) - 2)
        # The cubic with these values and slopes at both ends, solved as a linear system.
        a = np.array([[f[k]**3, f[k]**2, f[k], 1], [f[k + 1]**3, f[k + 1]**2, f[k + 1], 1],
                      [3 * f[k]**2, 2 * f[k], 1, 0], [3 * f[k + 1]**2, 2 * f[k + 1], 1, 0]])
        c = np.linalg.solve(a, [v[k], v[k + 1], m[k], m[k + 1]])
        out.append(np.polyval(c, x))
    return np.array(out)


def ref_bezier(keys: list[CurveKey], t):
    """Blender's rule, written out: handles clamped into their segment in frame, both
    shortened alike where they reach past each other; then x(s) = t by the cubic's roots."""
    f = np.array([k.frame for k in keys])
    v = np.array([k.value for k in keys])
    m = ref_slopes(f, v)
    out = []
    for x in t:
        x = min(max(x, f[0]), f[-1])
        k = min(max(i for i in range(len(f)) if f[i] <= x), len(f) - 2)
        span = f[k + 1] - f[k]
        r = keys[k].right or (f[k] + span / 3, v[k] + m[k] * span / 3)
        left = keys[k + 1].left or (f[k + 1] - span / 3, v[k + 1] - m[k + 1] * span / 3)
        d1 = np.array([r[0] - f[k], r[1] - v[k]])
        d2 = np.array([left[0] - f[k + 1], left[1] - v[k + 1]])
        d1[0] = np.clip(d1[0], 0, span)
        d2[0] = np.clip(d2[0], -span, 0)
        if d1[0] - d2[0] > span:
            scale = span / (d1[0] - d2[0])
            d1, d2 = d1 * scale, d2 * scale
        xs = [f[k], f[k] + d1[0], f[k + 1] + d2[0], f[k + 1]]
        ys = [v[k], v[k] + d1[1], v[k + 1] + d2[1], v[k + 1]]
        # Bernstein -> power basis: x(s) = a s^3 + b s^2 + c s + d.
        def poly(p):
            return [-p[0] + 3 * p[1] - 3 * p[2] + p[3], 3 * p[0] - 6 * p[1] + 3 * p[2],
                    -3 * p[0] + 3 * p[1], p[0]]
        px, py = poly(xs), poly(ys)
        roots = np.roots(np.trim_zeros([px[0], px[1], px[2], px[3] - x], "f")
                         if abs(px[0]) > 1e-14 else [px[1], px[2], px[3] - x])
        # The ends first, and the residual in Bernstein form (exact at s = 0 and 1): a
        # handle lying flat on a key makes x(s) - key ~ (1 - s)^3 there, so roots within
        # eps^(1/3) ~ 6e-6 of the end solve x(s) = key to rounding as well as the end
        # does, with values off by ~1e-5 (seed 1688066670); the key's own value wins the tie.
        candidates = [0.0, 1.0] + [min(max(r.real, 0.0), 1.0) for r in np.atleast_1d(roots)
                                   if abs(r.imag) < 1e-6]

        def bernstein(p, r):
            return ((1 - r)**3 * p[0] + 3 * (1 - r)**2 * r * p[1] + 3 * (1 - r) * r**2 * p[2]
                    + r**3 * p[3])

        s = min(candidates, key=lambda r: abs(bernstein(xs, r) - x))
        out.append(np.polyval(py, s))
    return np.array(out)


# -- interpolations ----------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["step", "linear", "smooth"])
def test_each_interpolation_matches_its_reference(seed, kind):
    rng = np.random.default_rng(seed)
    f, v = random_keys(rng, int(rng.integers(2, 9)))
    curve = Curve(list(zip(f, v, strict=True)), kind)
    t = probe_frames(rng, f)
    want = {"step": ref_step, "linear": ref_linear, "smooth": ref_smooth}[kind](f, v, t)
    np.testing.assert_allclose(curve(t), want, rtol=1e-9, atol=1e-9, err_msg=f"seed {seed}")
    np.testing.assert_allclose(curve(f), v, rtol=1e-12, atol=1e-12)  # through every key
    assert curve(float(f[0]) - 100) == v[0] and curve(float(f[-1]) + 100) == v[-1]  # held


def test_smooth_is_c1(seed):
    rng = np.random.default_rng(seed)
    f, v = random_keys(rng, 6)
    curve = Curve(list(zip(f, v, strict=True)), "smooth")
    h = 1e-6
    for x in f[1:-1]:
        left = (curve(x) - curve(x - h)) / h
        right = (curve(x + h) - curve(x)) / h
        assert abs(left - right) < 1e-4 * (1 + abs(left)), f"seed {seed}"


def test_bezier_matches_blenders_rule_with_wild_handles(seed):
    rng = np.random.default_rng(seed)
    f, v = random_keys(rng, 5)
    keys = []
    for i, (x, y) in enumerate(zip(f, v, strict=True)):
        # Handles anywhere: inside, past the neighbour key, or on the wrong side.
        left = (x + rng.uniform(-12, 3), y + rng.normal(0, 4)) if i and rng.random() < 0.8 else None
        right = (x + rng.uniform(-3, 12), y + rng.normal(0, 4)) if rng.random() < 0.8 else None
        keys.append(CurveKey(float(x), float(y), left, right))
    curve = Curve(keys, "bezier")
    t = probe_frames(rng, f)
    np.testing.assert_allclose(curve(t), ref_bezier(keys, t), rtol=1e-7, atol=1e-7,
                               err_msg=f"seed {seed}")
    # Its frame coordinate never turns back: sampled finely, the curve is a function.
    dense = np.linspace(f[0], f[-1], 4001)
    assert np.isfinite(curve(dense)).all()


def test_bezier_without_handles_is_the_smooth_curve(seed):
    rng = np.random.default_rng(seed)
    f, v = random_keys(rng, 6)
    t = probe_frames(rng, f)
    keys = list(zip(f, v, strict=True))
    np.testing.assert_allclose(Curve(keys, "bezier")(t), Curve(keys, "smooth")(t),
                               rtol=1e-9, atol=1e-9)


def test_overshoot_is_held_at_the_numbers_bounds():
    """A smooth curve between 0 and 10 dips below 0; as a birth rate (>= 0) it is held
    at 0 there, as a strength (unbounded) it dips."""
    keys = {"keys": [[0, 10], [10, 0], [11, 0], [20, 10]], "interpolation": "smooth"}
    scene = loads(json.dumps({"emitters": [{"birthRate": keys}],
                              "forces": [{"kernel": "normal", "strength": keys}]}))
    rate, strength = scene.emitters[0].birth_rate, scene.forces[0].strength
    t = np.linspace(0, 20, 401)
    assert strength(t).min() < -0.02  # the plain curve overshoots
    assert rate(t).min() == 0.0
    np.testing.assert_array_equal(rate(t), np.maximum(strength(t), 0.0))


# -- files and errors --------------------------------------------------------------------


def test_a_curve_file_is_read_relative_to_the_scene(tmp_path):
    (tmp_path / "curves").mkdir()
    (tmp_path / "curves" / "rate.json").write_text('{"keys": [[0, 2], [10, 12]]}')
    (tmp_path / "scene.psys").write_text(
        '{"emitters": [{"birthRate": {"curve": "curves/rate.json"}}]}')
    rate = particles.load(tmp_path / "scene.psys").emitters[0].birth_rate
    assert rate(5.0) == pytest.approx(7.0)


@pytest.mark.parametrize(
    ("curve", "where", "problem"),
    [
        ({"keys": [[0, 1], [5, 2], [5, 3]]}, "emitters[0].birthRate.keys[2][0]",
         "keys not in increasing frame order"),
        ({"keys": []}, "emitters[0].birthRate.keys", "too few items"),
        ({"keys": [{"frame": 0, "value": 1, "right": [1, 2, 3]}], "interpolation": "bezier"},
         "emitters[0].birthRate.keys[0].right", "too many items"),
        ({"keys": [[0, 1]], "interpolation": "cubic"}, "emitters[0].birthRate.interpolation",
         "unknown interpolation"),
        ({"keys": [[0, 1], [4, -2]]}, "emitters[0].birthRate.keys[1][1]", "too small"),
        ({"keys": [{"frame": 0, "value": 1, "left": [-1, 0]}]},
         "emitters[0].birthRate.keys[0].left", "handles only shape a bezier curve"),
        ({"curve": "nowhere.json"}, "emitters[0].birthRate.curve", "cannot read the curve file"),
    ],
)
def test_bad_curves_exit_2_naming_the_path_and_write_nothing(tmp_path, capsys, curve, where,
                                                            problem):
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps({"emitters": [{"birthRate": curve}]}))
    out = tmp_path / "out"
    assert cli_main(["run", str(scene), "-o", str(out), "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert f"{scene}: {where}: {problem}" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_an_error_inside_a_curve_file_names_that_file(tmp_path, capsys):
    (tmp_path / "pulse.json").write_text('{"keys": [[0, 1], [3, 2], [1, 5]]}')
    scene = tmp_path / "scene.psys"
    scene.write_text('{"forces": [{"kernel": "normal", "strength": {"curve": "pulse.json"}}]}')
    assert cli_main(["run", str(scene), "--no-output", "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'pulse.json'}: keys[2][0]: keys not in increasing frame order" in err


# -- animated values in a run ---------------------------------------------------------------


def test_pack_of_an_animated_force_is_the_static_forces_at_each_time(seed):
    rng = np.random.default_rng(seed)
    strength = Curve([(0, 1.0), (6, -2.0), (13, 4.0)], "smooth")
    x = Curve([(0, -1.0), (10, 1.0)], "linear")
    animated = Force("vortex", strength=strength, position=(x, 0.2, 0.0),
                     axis=(0.0, Curve([(0, 1.0), (8, 0.0)], "linear"), 1.0))
    system = System(forces=(animated,))
    for t in np.concatenate([rng.uniform(-2, 16, 20), [0.0, 6.0, 13.0]]):
        static = Force("vortex", strength=float(strength(t)), position=(float(x(t)), 0.2, 0.0),
                       axis=(0.0, float(animated.axis[1](t)), 1.0))
        np.testing.assert_array_equal(pack(system, t), pack(System(forces=(static,)), t))


@pytest.mark.parametrize("substeps", [1, 3])
def test_an_animated_force_moves_particles_as_the_static_one_at_each_substep(
        runtime, seed, substeps):
    """Symplectic Euler in float64 against the same steps in NumPy, the spring's strength
    taken from its curve at f + s / substeps for substep s of frame f."""
    if not runtime.has_fp64:
        pytest.skip("compared in float64")
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (40, 3))
    vel = rng.normal(0, 0.5, (40, 3))
    curve = Curve([(0, 0.5), (3, 6.0), (5, 1.0), (9, 3.0)], "smooth")
    spring = Force("harmonic", strength=curve, damping=0.3)
    dt = 0.02
    system = System(
        initial_particles=InitialParticles(particles=tuple(
            ExplicitParticle(tuple(p), tuple(v)) for p, v in zip(pos, vel, strict=True))),
        forces=(spring,),
        integration=Integration("symplectic-euler", dt, substeps, "float64"))
    sim = Simulation(system, runtime=runtime)
    p, v = pos.copy(), vel.copy()
    kind = spring.kind
    for frame in range(10):
        sim.step()
        for s in range(substeps):
            static = evaluated(spring, frame + s / substeps)
            v = v + dt * kind.accel(p, v, static)
            p = p + dt * v
        np.testing.assert_allclose(sim.positions, p, rtol=0, atol=1e-12,
                                   err_msg=f"seed {seed}, frame {frame}")


def test_the_plan_uploads_an_animated_forces_numbers_every_substep_and_a_static_scene_never():
    from particles.engine.build import plan_frame

    animated = System(forces=(Force("normal", strength=Curve([(0, 1), (9, 2)])),),
                      integration=Integration(substeps=3))
    static = System(forces=(Force("normal", strength=1.5),), integration=Integration(substeps=3))
    assert plan_frame(animated).bytes_per_frame("host->device", writing=False) > 0
    assert plan_frame(static).bytes_per_frame("host->device", writing=False) == 0


def test_an_animated_exposure_scales_the_frame(runtime):
    curve = Curve([(0, 0.5), (4, 2.0)], "linear")
    base = System(initial_particles=InitialParticles(count=300, box_min=(-1, -1, 0),
                                                    box_max=(1, 1, 0)),
                  render=Render(resolution=(64, 64), center=(0, 0), width=2.5, epsilon=0.1,
                                method="exact"))
    animated = System(initial_particles=base.initial_particles,
                      render=Render(resolution=(64, 64), center=(0, 0), width=2.5, epsilon=0.1,
                                    method="exact", exposure=curve))
    a, b = Simulation(base, runtime=runtime), Simulation(animated, runtime=runtime)
    for frame in range(1, 6):
        a.step()
        b.step()
        np.testing.assert_allclose(b.render(), a.render() * curve(frame), rtol=1e-5,
                                   atol=1e-6)


def test_curves_command_draws_every_curve(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    scene = tmp_path / "s.psys"
    scene.write_text(json.dumps({
        "emitters": [{"birthRate": {"keys": [[0, 1], [30, 9]], "interpolation": "smooth"},
                      "particle": {"x": {"keys": [[0, -1], [20, 1]]}}}],
        "forces": [{"kernel": "normal", "strength": {"keys": [
            {"frame": 0, "value": 0, "right": [5, 4]}, {"frame": 12, "value": 3}],
            "interpolation": "bezier"}}]}))
    out = tmp_path / "curves.png"
    assert cli_main(["curves", str(scene), "-o", str(out)]) == 0
    assert "3 curve(s)" in capsys.readouterr().out
    from PIL import Image

    assert Image.open(out).size[0] > 400
    assert cli_main(["curves", str(scene), "-o", str(out)]) == 2  # never replaced unasked
    assert cli_main(["curves", str(scene), "-o", str(out), "--overwrite"]) == 0


def test_a_curve_built_in_python_is_checked_where_it_is_used():
    with pytest.raises(ValueError, match="keys not in increasing frame order"):
        Curve([(0, 1), (0, 2)])
    with pytest.raises(ValueError, match=r"birthRate\.keys\[1\]\[1\]: too small"):
        Emitter(birth_rate=Curve([(0, 1), (5, -1)]))
    assert math.isclose(Emitter(birth_rate=Curve([(0, 1), (5, 3)])).birth_rate(2.5), 2.0)


def test_the_format_reference_documents_curves_and_every_emitter_key():
    from pathlib import Path

    from particles.scene import schema
    from particles.scene.curves import INTERPOLATIONS

    text = (Path(__file__).resolve().parents[1] / "docs" / "psys-format.md").read_text()
    curves = text.split("## Curves (NEW)")[1].split("\n## ")[0]
    for name in INTERPOLATIONS:
        assert f"`{name}`" in curves, name
    emitters = text.split("## `emitters[i]`")[1].split("\n## ")[0]
    for key in schema()["$defs"]["emitter"]["properties"]:
        assert f"| `{key}` |" in emitters, key
