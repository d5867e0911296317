"""The scene_seq rule of kinect-sim, without a bus: late and far-future states are ignored, and a
sequence that stays out of line for long enough is resynced to (issue 20, point 3)."""

from __future__ import annotations

from graspling.services.kinect_sim.scene_follower import FollowerConfig, SceneFollower, Verdict


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def follower(clock: Clock) -> SceneFollower:
    return SceneFollower(FollowerConfig(resync_after_s=1.0, min_out_of_line=3), clock)


def feed(rule: SceneFollower, clock: Clock, scene_seq: int, seconds: float, rate_hz: float = 40.0) -> list[Verdict]:
    """``scene_seq`` at ``rate_hz`` for ``seconds``, as icub-sim publishes world/state."""
    verdicts = []
    for _ in range(int(seconds * rate_hz)):
        clock.now += 1.0 / rate_hz
        verdicts.append(rule.offer(scene_seq))
    return verdicts


def test_the_same_and_newer_scenes_are_taken() -> None:
    clock = Clock()
    rule = follower(clock)
    assert set(feed(rule, clock, 5, 0.5)) == {Verdict.TAKE}
    assert rule.offer(6) is Verdict.TAKE and rule.high == 6 and rule.ignored == 0


def test_a_late_state_is_ignored_and_the_stream_goes_on() -> None:
    clock = Clock()
    rule = follower(clock)
    feed(rule, clock, 7, 0.2)
    assert rule.offer(6) is Verdict.IGNORE and rule.pending
    assert rule.offer(7) is Verdict.TAKE and not rule.pending
    assert rule.high == 7 and rule.ignored == 1 and rule.resyncs == 0


def test_one_far_future_state_is_ignored_and_freezes_nothing() -> None:
    clock = Clock()
    rule = follower(clock)
    feed(rule, clock, 1_000, 0.2)
    assert rule.offer(2**62) is Verdict.IGNORE
    assert set(feed(rule, clock, 1_000, 3.0)) == {Verdict.TAKE}
    assert rule.offer(1_001) is Verdict.TAKE and rule.high == 1_001 and rule.resyncs == 0


def test_a_jump_the_owner_could_have_made_in_the_time_is_taken() -> None:
    clock = Clock()
    rule = follower(clock)
    rule.offer(10)
    clock.now += 60.0  # a minute without states: up to 60 000 changes are possible
    assert rule.offer(10 + 50_000) is Verdict.TAKE


def test_a_stray_taken_first_is_left_after_the_resync_window() -> None:
    clock = Clock()
    rule = follower(clock)
    assert rule.offer(2**62) is Verdict.TAKE  # nothing to judge it by yet
    verdicts = feed(rule, clock, 42, 2.0)
    first = verdicts.index(Verdict.RESYNC)
    assert set(verdicts[:first]) == {Verdict.IGNORE} and set(verdicts[first + 1 :]) == {Verdict.TAKE}
    assert 0.95 <= (first + 1) / 40.0 <= 1.1  # about resync_after_s of states out of line
    assert rule.high == 42 and rule.resyncs == 1 and rule.last_resync == (2**62, 42)


def test_a_restarted_world_counting_from_zero_is_followed_again() -> None:
    clock = Clock()
    rule = follower(clock)
    feed(rule, clock, 900, 1.0)
    verdicts = feed(rule, clock, 0, 1.5)
    assert Verdict.RESYNC in verdicts and rule.high == 0
    assert rule.offer(1) is Verdict.TAKE and rule.resyncs == 1


def test_a_restarted_world_counting_from_the_wall_clock_is_followed_again() -> None:
    clock = Clock()
    rule = follower(clock)
    started_ms = 1_766_000_000_000
    feed(rule, clock, started_ms + 3, 1.0)
    clock.now += 5.0  # the restart: 5 s without states, then a counter an hour of milliseconds ahead
    verdicts = feed(rule, clock, started_ms + 3_600_000, 1.5)
    assert Verdict.RESYNC in verdicts and rule.high == started_ms + 3_600_000


def test_a_few_stragglers_do_not_resync() -> None:
    clock = Clock()
    rule = follower(clock)
    rule.offer(50)
    clock.now += 0.1
    assert rule.offer(3) is Verdict.IGNORE
    clock.now += 5.0  # long after, but only two states out of line
    assert rule.offer(3) is Verdict.IGNORE and rule.resyncs == 0
    assert rule.offer(3) is Verdict.RESYNC  # the third: five seconds of nothing but this sequence


def test_states_in_line_between_strays_keep_the_high_mark() -> None:
    clock = Clock()
    rule = follower(clock)
    rule.offer(77)
    for _ in range(200):  # five seconds of a stray publisher at 40 Hz beside the owner
        clock.now += 0.0125
        rule.offer(2**40)
        clock.now += 0.0125
        rule.offer(77)
    assert rule.high == 77 and rule.resyncs == 0 and rule.ignored == 200
