"""KinectSim: world states and geometry in, frames with the right scene_seq out."""

from __future__ import annotations

import numpy as np
import pytest

from graspling.services.kinect_sim.sensor import BadWorldState, KinectSim
from graspling.shared import codec
from graspling.shared import messages as m
from tests.kinect_sim.kinect_scenes import TABLE_POSITION, geometry, shape, table_top_scene, world_state


def test_no_frame_before_world_and_geometry_then_frames_of_that_scene():
    sim = KinectSim(seed=1)
    assert sim.next_frame(0.0) is None and not sim.geometry_wanted()
    geo, state = table_top_scene(scene_seq=5)
    sim.on_world_state(state)
    assert sim.geometry_wanted() and not sim.geometry_wanted()  # asked once
    assert sim.next_frame(0.0) is None
    sim.on_geometry(geo)
    points, depth = sim.next_frame(1.5)
    assert (points.seq, points.scene_seq, depth.seq, depth.scene_seq) == (1, 5, 1, 5)
    assert points.stamp == depth.stamp == 1.5 and depth.fx == 525.0
    codec.validate(points)
    codec.validate(depth)
    assert sim.frames.newest() is points
    assert np.isfinite(points.points[..., 2]).mean() > 0.3


def test_renders_only_when_the_scene_moves_but_renoises_every_frame():
    sim = KinectSim(seed=1)
    geo, state = table_top_scene()
    sim.on_world_state(state)
    sim.on_geometry(geo)
    first = sim.next_frame(0.0)[0]
    second = sim.next_frame(0.1)[0]
    assert sim.stats.renders == 1 and second.seq == first.seq + 1
    assert not np.array_equal(first.points, second.points, equal_nan=True)
    sim.on_world_state(state)  # the same poses again: nothing to draw
    sim.next_frame(0.2)
    assert sim.stats.renders == 1
    _, moved = table_top_scene(object_xy=(-0.40, 0.20), scene_seq=2)
    sim.on_world_state(moved)
    assert sim.next_frame(0.3)[0].scene_seq == 2 and sim.stats.renders == 2


def test_the_first_frame_of_a_scene_is_the_same_whatever_was_measured_before():
    """A frame's noise follows what it shows and how many frames of that showing came before: a scene
    placed again (on another run, or another simulated robot) looks the same to the featurizer."""
    geo, state = table_top_scene(scene_seq=1)
    _, elsewhere = table_top_scene(object_xy=(-0.40, 0.20), scene_seq=1)
    fresh = KinectSim(seed=1)
    fresh.on_world_state(state)
    fresh.on_geometry(geo)
    expected = fresh.next_frame(0.0)[0]
    busy = KinectSim(seed=1)
    busy.on_world_state(elsewhere)
    busy.on_geometry(geo)
    for i in range(3):
        busy.next_frame(0.1 * i)
    _, again = table_top_scene(scene_seq=2)  # the first scene, placed anew
    busy.on_world_state(again)
    first = busy.next_frame(1.0)[0]
    assert np.array_equal(first.points, expected.points, equal_nan=True)
    assert not np.array_equal(busy.next_frame(1.1)[0].points, expected.points, equal_nan=True)  # then fresh noise


def test_a_snapshot_is_the_scenes_first_frame_whoever_streams_or_asks_before():
    """What a snapshot shows follows from the scene alone: a camera that streamed frames, or answered
    other snapshots of the scene first, hands the experiment the same frame as an idle one."""
    geo, state = table_top_scene(scene_seq=1)
    _, moved = table_top_scene(object_xy=(-0.40, 0.20), scene_seq=2)
    idle, streaming = KinectSim(seed=4), KinectSim(seed=4)
    for sim in (idle, streaming):
        sim.on_world_state(state)
        sim.on_geometry(geo)
    assert idle.next_frame(0.0, stream=False) is None  # measured for the snapshot, not streamed
    streamed = [streaming.next_frame(0.1 * i)[0] for i in range(4)]
    assert not np.array_equal(streamed[1].points, streamed[2].points, equal_nan=True)  # the stream re-noises
    for sim in (idle, streaming):
        assert np.array_equal(sim.frames.newest().points, streamed[0].points, equal_nan=True)
    frames_before = idle.stats.frames
    for i in range(3):  # more snapshots of the unchanged scene: the same frame, nothing measured
        idle.next_frame(1.0 + i, stream=False)
    assert idle.stats.frames == frames_before and idle.frames.newest() is idle.frames.newest()
    for sim in (idle, streaming):
        sim.on_world_state(moved)
    idle.next_frame(2.0, stream=False)
    streaming.next_frame(2.0)
    streaming.next_frame(2.1)
    assert idle.frames.newest().scene_seq == streaming.frames.newest().scene_seq == 2
    assert np.array_equal(idle.frames.newest().points, streaming.frames.newest().points, equal_nan=True)


def test_a_move_of_a_few_micrometres_is_a_new_render():
    """No tolerance beyond the digest's rounding: the render always shows the newest pose."""
    geo, state = table_top_scene(scene_seq=1)
    sim = KinectSim(seed=1)
    sim.on_world_state(state)
    sim.on_geometry(geo)
    sim.next_frame(0.0, stream=False)
    nudged = m.WorldState(
        stamp=0.0,
        seq=2,
        scene_seq=1,
        names=state.names,
        positions=state.positions + 3e-6,
        orientations=state.orientations,
    )
    sim.on_world_state(nudged)
    sim.next_frame(0.1, stream=False)
    assert sim.stats.renders == 2 and sim.stats.frames == 2


def test_a_new_body_waits_for_geometry_and_frames_keep_the_old_scene():
    sim = KinectSim(seed=2)
    geo, state = table_top_scene(scene_seq=1)
    sim.on_world_state(state)
    sim.geometry_wanted()
    sim.on_geometry(geo)
    assert sim.next_frame(0.0)[0].scene_seq == 1
    names_with_cup = {"table": (TABLE_POSITION,), "object": ((-0.35, 0.15, -0.025),), "cup": ((-0.40, 0.25, -0.05),)}
    sim.on_world_state(world_state(names_with_cup, scene_seq=2))
    assert sim.geometry_wanted()
    assert not sim.geometry_wanted()  # one fetch at a time
    assert sim.next_frame(0.1)[0].scene_seq == 1  # cannot draw the cup yet: still scene 1
    sim.geometry_failed()
    assert sim.geometry_wanted()  # a failed fetch is retried
    bodies = {
        "table": [shape("box", (0.6, 1.0, 0.05))],
        "object": [shape("box", (0.06, 0.06, 0.15))],
        "cup": [shape("cylinder", (0.08, 0.08, 0.1))],
    }
    sim.on_geometry(geometry(bodies, scene_seq=2))
    assert sim.next_frame(0.2)[0].scene_seq == 2
    assert not sim.geometry_wanted()


def test_a_body_the_geometry_leaves_out_is_shapeless_and_does_not_block_frames():
    sim = KinectSim(seed=2)
    geo, _ = table_top_scene(scene_seq=3)
    with_marker = {"table": (TABLE_POSITION,), "object": ((-0.35, 0.15, -0.025),), "marker": ((0.0, 0.0, 0.0),)}
    sim.on_world_state(world_state(with_marker, scene_seq=3))
    assert sim.geometry_wanted()
    sim.on_geometry(geo)  # asked for after "marker" appeared, and without it: it has nothing to draw
    assert sim.next_frame(0.0)[0].scene_seq == 3
    assert not sim.geometry_wanted()
    # The arm moves: new scenes with the same names neither need geometry nor wait for it.
    with_marker["object"] = ((-0.36, 0.15, -0.025),)
    sim.on_world_state(world_state(with_marker, scene_seq=4))
    assert not sim.geometry_wanted()
    assert sim.next_frame(0.1)[0].scene_seq == 4


def test_bad_world_states_are_refused_and_the_old_one_kept():
    sim = KinectSim(seed=3)
    geo, state = table_top_scene()
    sim.on_world_state(state)
    sim.on_geometry(geo)
    bad = [
        m.WorldState(
            stamp=0, seq=2, scene_seq=1, names=["a", "b"], positions=np.zeros((1, 3)), orientations=np.zeros((1, 4))
        ),
        m.WorldState(
            stamp=0, seq=2, scene_seq=1, names=["a"], positions=np.zeros((1, 3)), orientations=np.zeros((1, 4))
        ),
        m.WorldState(
            stamp=0,
            seq=2,
            scene_seq=1,
            names=["a", "a"],
            positions=np.zeros((2, 3)),
            orientations=np.tile([0, 0, 0, 1.0], (2, 1)),
        ),
        m.WorldState(
            stamp=0,
            seq=2,
            scene_seq=1,
            names=["a"],
            positions=np.full((1, 3), 1e6),
            orientations=np.array([[0, 0, 0, 1.0]]),
        ),
    ]
    for state_ in bad:
        with pytest.raises(BadWorldState):
            sim.on_world_state(state_)
    assert sim.stats.rejected_states == len(bad)
    assert sim.next_frame(0.0)[0].scene_seq == 1


def test_an_older_scene_arriving_late_is_ignored():
    sim = KinectSim(seed=3)
    geo, newer = table_top_scene(scene_seq=4)
    _, older = table_top_scene(object_xy=(-0.4, 0.0), scene_seq=3)
    sim.on_world_state(newer)
    sim.on_world_state(older)
    sim.on_geometry(geo)
    assert sim.next_frame(0.0)[0].scene_seq == 4
