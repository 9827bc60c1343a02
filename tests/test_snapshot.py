"""The snapshot of a written frame: read back once, whatever the sinks that write it.

A run's sinks write from one :class:`~particles.snapshot.Snapshot` per frame, so each
state buffer is copied back at most once per written frame, and position Verlet's
velocities (estimated by evaluating the accelerations on the device) are evaluated once,
however many outputs read them. Energies computed from a snapshot are the live
simulation's, bit for bit.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import particles
from conftest import SYSTEMS
from particles.frames import run_frames
from particles.scene.model import Emitter, Integration, Render, System
from particles.simulation import Simulation
from particles.sinks import (
    AGES,
    COLORS,
    DEATHS,
    EMITTERS,
    ENERGY,
    FIXED,
    IDS,
    MASSES,
    POSITIONS,
    STATE,
    VELOCITIES,
    build_sinks,
    snapshot_arrays,
)
from particles.snapshot import ARRAYS, take_snapshot

#: Verlet with a pairwise force and a fixed particle: its velocities need the device's
#: accelerations, and its energies need every array the snapshot can carry.
ORBITS = SYSTEMS / "orbits.psys"
FRAMES = 4
HAS_USD = importlib.util.find_spec("pxr") is not None


def test_each_attribute_is_downloaded_once_per_written_frame(runtime, tmp_path):
    system = particles.load(ORBITS)
    plain = Simulation(system, runtime=runtime)
    plain.step(FRAMES)  # what the steps alone launch
    sim = Simulation(system, runtime=runtime)
    sinks = build_sinks(tmp_path / "png", cache=tmp_path / "ply", energy_log=tmp_path / "e.csv")
    if HAS_USD:
        sinks += build_sinks(None, cache=tmp_path / "points.usdc")
    assert sim.launcher.downloads == {}
    run_frames(sim, FRAMES, sinks)

    snapshots = FRAMES + 1  # frames 1 .. FRAMES, and frame 0 for the energy log
    downloads = sim.launcher.downloads
    assert downloads["particle_pos"] == snapshots, downloads
    assert max(downloads.values()) == snapshots, downloads
    for kernel in ("pair_forces", "acceleration"):  # the velocities, once a snapshot
        extra = sim.launch_counts[kernel] - plain.launch_counts[kernel]
        assert 0 < extra <= snapshots, (kernel, extra)
    assert len((tmp_path / "e.csv").read_text().splitlines()) == 1 + snapshots
    assert len(list((tmp_path / "ply").glob("points_*.ply"))) == FRAMES
    assert len(list((tmp_path / "png").glob("frame_*.png"))) == FRAMES


def test_a_snapshot_reads_back_only_what_is_asked(runtime):
    sim = Simulation(particles.load(ORBITS), runtime=runtime)
    sim.step(1)
    snap = take_snapshot(sim, frozenset({IDS, AGES}))  # both kept on the host
    assert sim.launcher.downloads == {}
    assert snap.positions is None and snap.velocities is None and snap.masses is None
    np.testing.assert_array_equal(snap.ids, sim.ids)
    np.testing.assert_array_equal(snap.ages, sim.ages)
    assert (snap.frame, snap.time, snap.timestep) == (1, sim.time, sim.timestep)
    with pytest.raises(ValueError, match="positions"):
        snap.energy_terms(sim.system)


def test_snapshot_energies_are_the_simulations_bit_for_bit(runtime):
    sim = Simulation(particles.load(ORBITS), runtime=runtime)
    sim.step(3)
    snap = take_snapshot(sim, ENERGY)
    assert snap.energy_terms(sim.system) == sim.energy_terms()
    np.testing.assert_array_equal(snap.angular_momentum(), sim.angular_momentum())
    np.testing.assert_array_equal(snap.positions, sim.positions)
    np.testing.assert_array_equal(snap.velocities, sim.velocities)
    np.testing.assert_array_equal(snap.fixed, [True, False, False, False])
    assert not snap.positions.flags.writeable  # shared by every sink of the frame


def test_every_array_of_a_colour_scene(runtime):
    emitter = Emitter(birth_rate=12, initial_velocity=1.5, lifetime=3, color=(1.0, 0.5, 0.25))
    system = System(emitters=(emitter,), integration=Integration("verlet", 0.01, 2),
                    render=Render(resolution=(33, 21)))
    sim = Simulation(system, runtime=runtime)
    sim.step(2)
    snap = take_snapshot(sim, snapshot_arrays(frozenset({STATE})))
    assert "particle_color" in sim.launcher.downloads
    assert set(sim.launcher.downloads.values()) == {1}, sim.launcher.downloads
    for name in ARRAYS - {FIXED}:
        np.testing.assert_array_equal(getattr(snap, name), getattr(sim, name), err_msg=name)
    assert snap.colors.shape == snap.positions.shape


def test_sinks_declare_what_they_read(tmp_path):
    (ply,) = build_sinks(None, cache=tmp_path / "ply")
    (log,) = build_sinks(None, energy_log=tmp_path / "e.csv")
    assert ply.needs == {POSITIONS, VELOCITIES, IDS, AGES}
    assert log.needs == ENERGY == {POSITIONS, VELOCITIES, MASSES, FIXED}
    if HAS_USD:
        (usd,) = build_sinks(None, cache=tmp_path / "points.usdc")
        assert usd.needs == {POSITIONS, VELOCITIES, IDS, AGES, COLORS, DEATHS, EMITTERS}
    assert snapshot_arrays(frozenset({STATE})) == ARRAYS
