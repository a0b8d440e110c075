"""The signing policy on real links (``LinkManager`` with a UDP link on loopback) fed by a real
pymavlink encoder: the parts the process test does not reach quickly — the relaxed
``XC_SIGN_REQUIRE`` 0, the rate bound of the reports, a forged future timestamp, a corrupt
key file, an unsigned SETUP_SIGNING while a key is set."""

from __future__ import annotations

import json
import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink.links import LinkManager
from autopilot.mavlink.signing import (
    REPORT_INTERVAL_S,
    SigningPolicy,
    frame_info,
    passphrase_key,
    signature_matches,
    wall_timestamp,
)

M = mavlink2
KEY = passphrase_key("policy-test")
SYSID = 7


class Client:
    """A ground station on a UDP socket with its own pymavlink encoder."""

    def __init__(self, port: int, key: bytes | None = None, link_id: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.addr = ("127.0.0.1", port)
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = wall_timestamp(1.7e9)  # the policy clock of these tests
            self.mav.signing.sign_outgoing = True

    def frame(self, msg) -> bytes:
        return bytes(msg.pack(self.mav))

    def send(self, msg) -> bytes:
        buf = self.frame(msg)
        self.sock.sendto(buf, self.addr)
        return buf

    def close(self) -> None:
        self.sock.close()


def _param_set(value: float = 1.0):
    return M.MAVLink_param_set_message(SYSID, 1, b"WPNAV_SPEED", value, M.MAV_PARAM_TYPE_REAL32)


def _manager(tmp_path, params=None, clock=lambda: 1.7e9):
    mgr = LinkManager(SYSID, 1, None)
    link = mgr.add_url("udpin:127.0.0.1:0")
    policy = SigningPolicy(tmp_path / "signing.json", SYSID, params if params is not None else {}, clock=clock)
    mgr.set_signing(policy)
    return mgr, link, policy


def _receive(mgr, now_s: float = 1.0, polls: int = 20) -> list[str]:
    out = []
    for _ in range(polls):
        got = mgr.poll(0.05, now_s)
        out += [m.get_type() for _lk, m in got]
        if not got and out:
            break
    return out


def _set_key(mgr, link, policy, port: int) -> None:
    c = Client(port)
    c.send(M.MAVLink_setup_signing_message(SYSID, 1, list(KEY), 0))
    _receive(mgr)
    c.close()
    assert policy.key == KEY


def test_setup_signing_sets_the_key_atomically_and_signed_frames_pass(tmp_path):
    mgr, link, policy = _manager(tmp_path)
    port = link.local_address[1]
    _set_key(mgr, link, policy, port)
    saved = json.loads((tmp_path / "signing.json").read_text())
    assert saved["secret_key_hex"] == KEY.hex() and saved["timestamp"] > 0
    good = Client(port, KEY)
    good.send(_param_set())
    assert _receive(mgr) == ["PARAM_SET"]
    bad = Client(port)
    bad.send(_param_set())
    assert _receive(mgr, polls=5) == []
    assert policy.rejected["unsigned"] == 1 and link.sign_rejected == 1
    mgr.close()


def test_reports_are_rate_bounded_and_count_every_rejection(tmp_path):
    mgr, link, policy = _manager(tmp_path)
    port = link.local_address[1]
    _set_key(mgr, link, policy, port)
    policy.tick(0.0)
    bad = Client(port)
    texts = []
    for k in range(40):  # 40 unsigned writes over 10 s of sim time
        bad.send(_param_set(float(k)))
        now = 0.25 * k
        mgr.poll(0.05, now)
        texts += [t for _sev, t in policy.tick(now) if "rejected" in t]
    assert policy.rejected["unsigned"] == 40
    assert 1 <= len(texts) <= 10.0 / REPORT_INTERVAL_S + 1, texts
    assert all(t.startswith("Signing: ") and len(t) <= 50 for t in texts)
    mgr.close()


def test_require_zero_enforces_only_links_that_have_signed(tmp_path):
    params = {"XC_SIGN_REQUIRE": 0}
    mgr, link, policy = _manager(tmp_path, params)
    port = link.local_address[1]
    _set_key(mgr, link, policy, port)
    plain = Client(port)
    plain.send(_param_set())
    assert _receive(mgr) == ["PARAM_SET"]  # nothing signed on this link yet: open
    wrong = Client(port, passphrase_key("wrong"), link_id=3)
    wrong.send(_param_set())
    assert _receive(mgr, polls=5) == []  # a bad signature is never accepted, even on an open link
    assert policy.rejected["bad_signature"] == 1
    plain.send(M.MAVLink_setup_signing_message(SYSID, 1, [0] * 32, 0))
    _receive(mgr, polls=5)
    assert policy.key == KEY and policy.setups_refused == 1  # unsigned key removal refused
    good = Client(port, KEY, link_id=2)
    good.send(_param_set())
    assert _receive(mgr) == ["PARAM_SET"]
    plain.send(_param_set())  # the link has now carried a signed frame: enforced
    assert _receive(mgr, polls=5) == []
    params["XC_SIGN_REQUIRE"] = 1
    assert policy.link_enforced(link)
    mgr.close()


def test_forged_future_timestamp_does_not_lock_out_the_real_sender(tmp_path):
    mgr, link, policy = _manager(tmp_path)
    port = link.local_address[1]
    _set_key(mgr, link, policy, port)
    good = Client(port, KEY, link_id=4)
    good.send(_param_set())
    assert _receive(mgr) == ["PARAM_SET"]
    forger = Client(port, passphrase_key("forger"), link_id=4)  # same stream, far future timestamp
    forger.mav.signing.timestamp = good.mav.signing.timestamp + 10**9
    forged = forger.send(_param_set())
    assert _receive(mgr, polls=5) == []
    info = frame_info(forged)
    assert info.signed and not signature_matches(KEY, forged)
    good.send(_param_set(2.0))
    assert _receive(mgr) == ["PARAM_SET"]
    mgr.close()


def test_replay_is_classified_and_a_zero_key_disables_signing(tmp_path):
    mgr, link, policy = _manager(tmp_path)
    port = link.local_address[1]
    _set_key(mgr, link, policy, port)
    good = Client(port, KEY, link_id=5)
    frame = good.send(_param_set())
    assert _receive(mgr) == ["PARAM_SET"]
    good.sock.sendto(frame, good.addr)
    assert _receive(mgr, polls=5) == []
    assert policy.rejected["replay"] == 1
    good.send(M.MAVLink_setup_signing_message(SYSID, 1, [0] * 32, 0))
    _receive(mgr)
    assert policy.key is None
    plain = Client(port)
    plain.send(_param_set())
    assert _receive(mgr) == ["PARAM_SET"]
    assert json.loads((tmp_path / "signing.json").read_text())["secret_key_hex"] is None
    mgr.close()


def test_corrupt_key_file_is_set_aside_and_reported(tmp_path):
    (tmp_path / "signing.json").write_text('{"format": "xcell-signing", "version": 1, "secret_key_hex": "zz"')
    policy = SigningPolicy(tmp_path / "signing.json", SYSID)
    assert policy.load_status == "corrupt" and policy.key is None
    assert (tmp_path / "signing.json.corrupt-1").exists()
    assert any("corrupt" in t for _s, t in policy.tick(0.0))
    (tmp_path / "signing.json").write_text(json.dumps(
        {"format": "xcell-signing", "version": 1, "secret_key_hex": "ab" * 16, "timestamp": 5}))
    assert SigningPolicy(tmp_path / "signing.json", SYSID).load_status == "corrupt"  # 16-byte key


def test_timestamp_never_goes_back_across_restarts(tmp_path):
    mgr, link, policy = _manager(tmp_path, clock=lambda: 1.7e9)
    _set_key(mgr, link, policy, link.local_address[1])
    for _ in range(100):
        link.send_message(M.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3), 1.0)
    mgr.close()
    saved = json.loads((tmp_path / "signing.json").read_text())["timestamp"]
    later = SigningPolicy(tmp_path / "signing.json", SYSID, clock=lambda: 1.0e9)  # a clock gone back
    assert later.key == KEY and later.timestamp() >= saved
