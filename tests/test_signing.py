"""MAVLink 2 signing on a real ``xcell-vehicle`` (issue 13 item 2), with pymavlink's own signing
and the real, unmodified MAVProxy typing ``signing setup KEY``.

One vehicle (lockstep, ``--speedup 0``) serves the module; the tests run in file order: before
a key everything is accepted; MAVProxy sets the key; then unsigned, wrongly signed and
replayed writes are refused (and reported in a STATUSTEXT), read-only telemetry follows
``XC_SIGN_TLM_OPEN``; finally the vehicle is stopped and started again on the same state
directory, and the key and the replay table are still in force.
"""

from __future__ import annotations

import json
import os
import stat

import pytest
from pymavlink import mavutil

from autopilot.harness.link import DEFAULT_RATES, VehicleLink
from autopilot.harness.vehicle import SimVehicle
from autopilot.mavlink.signing import KEY_FILE_NAME, passphrase_key
from tests.clients import MavProxy, mavproxy_executable

MAV = mavutil.mavlink
PASSPHRASE = "xcell-signing-test"  # one word: MAVProxy takes the first argument
KEY = passphrase_key(PASSPHRASE)
WRONG_KEY = passphrase_key("not the key")
PARAM = "WPNAV_SPEED"


def _connect(v: SimVehicle, key: bytes | None = None, *, accept_all: bool = False,
             link_id: int = 7, source_system: int = 255) -> VehicleLink:
    link = VehicleLink.connect(f"tcp:127.0.0.1:{v.process.tcp_port}", wall_timeout_s=60.0,
                               alive=v.process.alive, diagnostics=v.diagnostics,
                               source_system=source_system)
    if key is not None:
        cb = (lambda _mav, _msg_id: True) if accept_all else None
        link.mavlink.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=cb, link_id=link_id)
        link.request_rates(DEFAULT_RATES)  # the unsigned requests of connect() were refused
    # a fresh link's sim clock starts at 0: wait for the vehicle's time before any sim wait
    link.wait_until(lambda: link.sim_s > 0.0, 1e9, "first timed message", wall_timeout_s=60.0)
    return link


def _param(link: VehicleLink, name: str = PARAM) -> float:
    link.send(link.mav.param_request_read_send, link.sysid, 1, name.encode(), -1)
    return link.wait_message("PARAM_VALUE", lambda m: m.param_id == name, 5.0, f"PARAM_VALUE {name}").param_value


def _set(link: VehicleLink, value: float, name: str = PARAM) -> None:
    link.send(link.mav.param_set_send, link.sysid, 1, name.encode(), value, MAV.MAV_PARAM_TYPE_REAL32)


def _key_file(run_dir, v: SimVehicle):
    return os.path.join(run_dir, "state", f"instance-{v.instance}", KEY_FILE_NAME)


class _SimWait:
    """Adapter for ``tests.clients.MavProxy.expect``: waits on the vehicle's sim time."""

    def __init__(self, link: VehicleLink) -> None:
        self.wait = link.wait_until


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("signing"))
    v = SimVehicle.start(run_dir, connect=False)
    state = {"dir": run_dir, "v": v, "links": []}
    try:
        yield state
    finally:
        for conn in state["links"]:
            conn.close()
        state["v"].stop()


def _link(run, *args, **kw) -> VehicleLink:
    lk = _connect(run["v"], *args, **kw)
    run["links"].append(lk.mavlink)
    return lk


def test_without_a_key_unsigned_writes_are_accepted(run):
    plain = _link(run)
    _set(plain, 600.0)
    plain.wait_until(lambda: _param(plain) == 600.0, 5.0, "unsigned PARAM_SET applied")
    assert not os.path.exists(_key_file(run["dir"], run["v"]))


def test_mavproxy_signing_setup_sets_the_key_and_its_signed_writes_work(run):
    if mavproxy_executable() is None:
        pytest.skip("mavproxy.py is not on this environment's PATH")
    v = run["v"]
    watch = _link(run, KEY, accept_all=True)  # a signed observer (accepts the unsigned pre-key frames)
    mp = MavProxy(v.process.tcp_port, os.path.join(run["dir"], "mavproxy"))
    try:
        mp.expect(_SimWait(watch), r"Received \d+ parameters", 0, sim_timeout_s=60.0)
        mark = mp.send(f"signing setup {PASSPHRASE}")
        mp.expect(_SimWait(watch), r"Sent secret_key", mark)
        watch.wait_until(lambda: os.path.exists(_key_file(run["dir"], v)), 10.0, "signing.json written")
        with open(_key_file(run["dir"], v), encoding="utf-8") as f:
            saved = json.load(f)
        assert saved["secret_key_hex"] == KEY.hex()  # sha256(passphrase), as MAVProxy derives it
        assert stat.S_IMODE(os.stat(_key_file(run["dir"], v)).st_mode) == 0o600
        mp.send(f"param set {PARAM} 650")
        watch.wait_until(lambda: _param(watch) == 650.0, 10.0, "MAVProxy's signed PARAM_SET applied")
        mark = mp.send(f"param show {PARAM}")
        mp.expect(_SimWait(watch), rf"{PARAM}\s+650(\.0*)?\b", mark)
    finally:
        mp.stop()
    assert any("Signing key set" in t for t in watch.statustexts())


def test_unsigned_commands_parameter_and_mission_writes_are_rejected_and_reported(run):
    signed = _link(run, KEY, link_id=11)
    plain = _link(run)  # XC_SIGN_TLM_OPEN 1 (default): telemetry and reads still flow to it
    assert _param(plain) == 650.0
    _set(plain, 111.0)
    plain.send(plain.mav.command_long_send, plain.sysid, 1, MAV.MAV_CMD_DO_SET_MODE, 0,
               MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 0, 0, 0, 0, 0)
    plain.send(plain.mav.mission_count_send, plain.sysid, 1, 3, MAV.MAV_MISSION_TYPE_MISSION)
    got = []
    plain.mavlink.message_hooks.append(
        lambda _c, m: got.append(m.get_type()) if m.get_type() in (
            "COMMAND_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK") else None)
    text = signed.wait_message("STATUSTEXT", lambda m: "rejected" in m.text, 8.0, "signing report").text
    assert text.startswith("Signing: ")
    plain.wait_sim(2.0)
    assert got == [], f"the vehicle answered unsigned writes: {got}"
    assert _param(signed) == 650.0
    assert signed.heartbeat().custom_mode != 5  # the unsigned DO_SET_MODE to LOITER was not obeyed
    # the same requests signed are obeyed
    signed.send(signed.mav.mission_count_send, signed.sysid, 1, 1, MAV.MAV_MISSION_TYPE_MISSION)
    signed.wait_message(("MISSION_REQUEST_INT", "MISSION_REQUEST"), None, 5.0, "signed upload answered")
    ack = signed.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_SYS_STATUS, 500000)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED


def test_wrong_key_is_rejected(run):
    signed = _link(run, KEY, link_id=12)
    wrong = _link(run, WRONG_KEY, accept_all=True, link_id=13)
    _set(wrong, 222.0)
    wrong.wait_sim(2.0)
    assert _param(signed) == 650.0


def test_replayed_frames_are_rejected_on_the_same_and_on_another_link(run):
    signed = _link(run, KEY, link_id=14)
    frame_a = signed.mav.param_set_encode(signed.sysid, 1, PARAM.encode(), 610.0,
                                          MAV.MAV_PARAM_TYPE_REAL32).pack(signed.mav)
    with signed.lock:
        signed.mavlink.write(frame_a)
    signed.wait_until(lambda: _param(signed) == 610.0, 5.0, "signed frame A applied")
    _set(signed, 620.0)
    signed.wait_until(lambda: _param(signed) == 620.0, 5.0, "signed PARAM_SET 620 applied")
    signed.wait_sim(5.5)  # the next rejection report comes at once
    with signed.lock:
        signed.mavlink.write(frame_a)  # replay on the same link
    text = signed.wait_message("STATUSTEXT", lambda m: "rejected" in m.text, 8.0, "replay report").text
    assert "replayed PARAM_SET" in text, text
    other = _link(run)
    with other.lock:
        other.mavlink.write(frame_a)  # replay on a new link
    other.wait_sim(2.0)
    assert _param(signed) == 620.0
    run["frame_a"] = bytes(frame_a)


def test_telemetry_reaches_unsigned_listeners_only_while_the_parameter_allows_it(run):
    signed = _link(run, KEY, link_id=15)
    _set(signed, 0.0, "XC_SIGN_TLM_OPEN")
    signed.wait_until(lambda: _param(signed, "XC_SIGN_TLM_OPEN") == 0.0, 5.0, "XC_SIGN_TLM_OPEN 0")
    raw = mavutil.mavlink_connection(f"tcp:127.0.0.1:{run['v'].process.tcp_port}", source_system=254,
                                     retries=0, autoreconnect=False)
    run["links"].append(raw)
    try:
        signed.wait_sim(3.0)
        heard = [m for m in iter(lambda: raw.recv_match(blocking=False), None)
                 if m.get_type() != "BAD_DATA" and m.get_srcSystem() == signed.sysid]
        assert heard == [], f"unsigned listener got {[m.get_type() for m in heard][:5]}"
    finally:
        _set(signed, 1.0, "XC_SIGN_TLM_OPEN")
        signed.wait_until(lambda: _param(signed, "XC_SIGN_TLM_OPEN") == 1.0, 5.0, "XC_SIGN_TLM_OPEN 1")
    signed.wait_sim(1.5)
    heard = [m for m in iter(lambda: raw.recv_match(blocking=False), None) if m.get_type() == "HEARTBEAT"]
    assert heard, "telemetry did not resume with XC_SIGN_TLM_OPEN 1"


def test_key_and_replay_table_survive_a_restart(run):
    v = run["v"]
    for lk in run["links"]:
        lk.close()
    run["links"] = []
    instance = v.instance
    v.stop()
    run["v"] = v = SimVehicle.start(run["dir"], instance=instance, connect=False)
    signed = _link(run, KEY, link_id=16)
    plain = _link(run)
    _set(plain, 333.0)
    with plain.lock:
        plain.mavlink.write(run["frame_a"])  # replay from before the restart
    plain.wait_sim(2.0)
    assert _param(signed) == 620.0
    _set(signed, 640.0)
    signed.wait_until(lambda: _param(signed) == 640.0, 5.0, "signed PARAM_SET after restart")
