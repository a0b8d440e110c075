"""The fleet clock's vehicle-side logic (autopilot.fleet_sync, FLEET_PROTOCOL §D): pure."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from autopilot.fleet_sync import Decision, FleetSync, release_ms, release_of, tick_period_us

T_US = 100_000  # 10 Hz


def test_period_is_a_whole_number_of_hil_steps():
    assert tick_period_us(10) == 100_000
    assert tick_period_us(40) == 25_000
    assert tick_period_us(400) == 2_500
    assert tick_period_us(0.5) == 2_000_000
    for bad in (3, 7, 1000, 0, -10, float("nan"), float("inf"), "ten"):
        with pytest.raises(ValueError):
            tick_period_us(bad)


def test_ticks_are_exact_integer_microseconds():
    fs = FleetSync(10)
    assert fs.tick_of(0) == 0
    assert fs.tick_of(1_100_000) == 11
    assert fs.tick_of(1_102_500) is None
    assert fs.tick_ms(11) == 1100
    assert release_ms(3, 2_500) == 7  # 7.5 ms truncated, as a uint32 time_boot_ms


def test_waits_at_t0_until_the_first_release():
    fs = FleetSync(10, timeout_s=5.0)
    assert fs.arrive(0, now_wall_s=100.0) is True
    assert fs.poll(101.0) is Decision.WAIT
    assert fs.on_release(0, 0)
    assert fs.poll(101.1) is Decision.GO
    assert fs.mode == "sync"
    # the next tick waits again until its own release
    assert fs.arrive(1, 101.2) is True
    assert fs.poll(101.3) is Decision.WAIT
    assert fs.on_release(1, 100)
    assert fs.poll(101.3) is Decision.GO


def test_a_release_received_early_lets_the_tick_pass_without_waiting():
    fs = FleetSync(10)
    fs.on_release(0, 0)
    assert fs.arrive(0, 0.0) is False
    assert fs.on_release(3, 300)  # the ground station released up to tick 3
    assert [fs.arrive(j, 0.0) for j in (1, 2, 3, 4)] == [False, False, False, True]


def test_release_must_match_its_tick_time():
    fs = FleetSync(10)
    fs.arrive(0, 0.0)
    assert not fs.on_release(0, 5)  # time_boot_ms of another rate / corrupt sender
    assert not fs.on_release(-1, 0)
    assert fs.counters.rejected == 2
    assert fs.poll(0.1) is Decision.WAIT


def test_older_release_is_ignored():
    fs = FleetSync(10)
    fs.on_release(0, 0)
    fs.arrive(0, 0.0)
    fs.on_release(5, 500)
    for j in range(1, 7):
        fs.arrive(j, 0.0)
    assert fs.waiting and fs.current == 6
    assert not fs.on_release(4, 400)
    assert fs.counters.stale == 1
    assert fs.poll(0.1) is Decision.WAIT


def test_timeout_loses_the_clock_and_a_new_release_resyncs():
    fs = FleetSync(10, timeout_s=2.0)
    fs.on_release(0, 0)
    fs.arrive(0, 0.0)
    assert fs.arrive(1, 10.0)
    assert fs.poll(11.99) is Decision.WAIT
    assert fs.poll(12.0) is Decision.LOST
    assert fs.mode == "free" and fs.counters.losses == 1
    # flies on: no waiting while free
    assert [fs.arrive(j, 13.0) for j in (2, 3, 4)] == [False, False, False]
    # a release for a passed tick stays ignored; one for the current tick re-enters sync
    assert not fs.on_release(3, 300)
    assert fs.mode == "free"
    assert fs.on_release(4, 400)
    assert fs.mode == "sync" and fs.counters.resyncs == 1
    assert fs.arrive(5, 14.0) is True  # waits again from the next tick
    assert fs.poll(14.1) is Decision.WAIT


def test_no_first_release_runs_free_after_the_timeout():
    fs = FleetSync(10, timeout_s=1.0)
    assert fs.arrive(0, 0.0)
    assert fs.poll(1.0) is Decision.LOST
    assert fs.counters.releases == 0
    assert fs.arrive(1, 1.1) is False
    fs.on_release(7, 700)  # ticks appear: back in step
    assert fs.mode == "sync"
    assert [fs.arrive(j, 1.2) for j in range(2, 9)] == [False] * 6 + [True]


def test_resend_every_quarter_second_while_waiting():
    fs = FleetSync(10, timeout_s=5.0, resend_s=0.25)
    fs.arrive(0, 0.0)
    due = [t / 100 for t in range(0, 100) if fs.resend_due(t / 100)]
    assert due == [0.25, 0.5, 0.75]
    fs.on_release(0, 0)
    fs.poll(1.0)
    assert not fs.resend_due(2.0)


def test_sim_time_going_back_starts_over():
    fs = FleetSync(10)
    fs.on_release(0, 0)
    for j in range(0, 5):
        fs.on_release(j, j * 100)
        fs.arrive(j, 0.0)
    assert fs.arrive(0, 1.0) is True  # SITL restarted: wait at t_0 for a new first release
    assert fs.mode == "start" and fs.released is None


def test_bad_timeout_rejected():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            FleetSync(10, timeout_s=bad)


def test_release_of_reads_named_value_int():
    enc = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    p = mav2.MAVLink(None)
    (m,) = p.parse_buffer(enc.named_value_int_encode(1200, b"FLEET_TICK", 12).pack(enc))
    assert release_of(m) == (12, 1200)
    (other,) = p.parse_buffer(enc.named_value_int_encode(1200, b"FLEET_TOCK", 12).pack(enc))
    assert release_of(other) is None
    (hb,) = p.parse_buffer(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc))
    assert release_of(hb) is None
