"""Issue 13 item 6, kill -9 anywhere: parameters, missions and the signing key survive SIGKILL.

A loop of cycles, each: start the real autopilot (``autopilot.cli.autopilot.main``, forked by
:mod:`tests.autopilot_zygote`; no SITL -- the autopilot serves MAVLink without one), connect a
pymavlink client over TCP, read back every tracked parameter (and every third cycle the
mission) and compare with what the files said, then run parameter sets, mission uploads and
SETUP_SIGNING key changes in a random order until SIGKILL at a random moment; read whatever
answers were already on the wire; look at the files; restart.

What is checked after every kill, from the files (before the restart) and over MAVLink (after
it), for the parameters, the mission (items 1..n; seq 0 is home) and the signing key:

* the value is either the last one acknowledged (PARAM_VALUE, MISSION_ACK accepted, the
  STATUSTEXT "Signing key set") or one sent after that acknowledgement -- never missing,
  never a mixture, never a default in place of an acknowledged value;
* every file parses and passes the loader's checks: no ``.corrupt-N`` file ever appears and
  the autopilot never logs a corrupt file or a traceback;
* the temporary files of interrupted writes (kills between the temp file and the rename) are
  counted, and gone after the restart;
* the killed autopilot leaves no process behind in its process group.

The default test runs :data:`DEFAULT_KILLS` cycles (a restart costs the autopilot's own
start-up, about 1.2 s on a quiet machine and 5-10 s on a loaded one: controller and observer
design, the identification worker); ``--runslow`` runs :data:`SLOW_KILLS` (24 min at load
13-20). The figures (kills, kills that hit a write, acknowledgements outstanding at the kill)
are printed. Random kills of the whole autopilot rarely land inside a write (5 of 200), so
``test_persist_kill9_during_writes`` also kills, 200 times, a process that does nothing but
atomic writes (about half of those kills interrupt a write).
"""

from __future__ import annotations

import errno
import json
import os
import random
import select
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.harness.launch import free_instances, release_instance, tcp_port
from autopilot.mavlink.params import standard_registry

REPO = Path(__file__).resolve().parent.parent
DEFAULT_KILLS = 8
SLOW_KILLS = 200
#: the parameters set and checked (no side effects beyond the flight tunables)
TRACKED = ("FS_GCS_TIMEOUT", "FENCE_ALT_MAX", "RTL_ALT", "WPNAV_SPEED", "WPNAV_RADIUS",
           "WPNAV_ACCEL", "LAND_SPEED")
GCS_SYSID, GCS_COMPID = 255, 190
HOME_LAT_E7, HOME_LON_E7 = 423_600_000, -710_940_000
EPOCH_2015 = 1420070400
#: the answer of a started autopilot, wall seconds (a loaded machine)
START_WALL_S = 60.0
OP_WALL_S = 6.0


# ----------------------------------------------------------------------------- the fork server
class Zygote:
    """:mod:`tests.autopilot_zygote` as a child process."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.autopilot_zygote"], cwd=REPO,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def _ask(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        reply = self.proc.stdout.readline().strip()
        if not reply or reply.startswith("error"):
            raise RuntimeError(f"autopilot zygote: {line!r} -> {reply!r}")
        return reply

    def spawn(self, stderr_path: Path, args: list[str]) -> int:
        return int(self._ask(" ".join(["spawn", str(stderr_path), *args])))

    def wait(self, pid: int) -> int:
        return int(self._ask(f"wait {pid}"))

    def close(self) -> None:
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
            self.proc.wait(10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()


# ----------------------------------------------------------------------------- what may be on disk
@dataclass
class Expect:
    """What a stored value may be: the last acknowledged one or one sent after it."""

    acked: object
    after: list = field(default_factory=list)

    def allowed(self) -> list:
        return [self.acked, *self.after]

    def sent(self, value: object) -> None:
        self.after.append(value)

    def ack(self, value: object) -> bool:
        """An acknowledgement of ``value``; False if it was never sent (a protocol error)."""
        if value == self.acked and not self.after:
            return True
        if value not in self.after:
            return value == self.acked
        k = self.after.index(value)
        self.acked, self.after = value, self.after[k + 1:]
        return True

    def settle(self, value: object) -> None:
        self.acked, self.after = value, []


@dataclass
class Figures:
    kills: int = 0
    kills_in_write: int = 0  # a temp file of an interrupted atomic write was left
    kills_during_start: int = 0
    outstanding_at_kill: int = 0  # requests sent but not acknowledged when the kill came
    acks: dict = field(default_factory=lambda: {"param": 0, "mission": 0, "signing": 0})
    sent: dict = field(default_factory=lambda: {"param": 0, "mission": 0, "signing": 0})
    mission_downloads: int = 0
    orphans: int = 0
    start_wall_s: list = field(default_factory=list)


# ----------------------------------------------------------------------------- the client
class _SockFile:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, buf: bytes) -> None:
        self.sock.sendall(buf)


class Client:
    """A pymavlink MAVLink 2 endpoint on a plain TCP socket (so its reads can be drained after
    the peer died), signing with ``key`` when it is set."""

    def __init__(self, sock: socket.socket, sysid: int, key: bytes | None) -> None:
        self.sock = sock
        self.sysid = sysid
        self.mav = mavlink2.MAVLink(_SockFile(sock), srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        self.set_key(key)
        self.eof = False

    def set_key(self, key: bytes | None) -> None:
        s = self.mav.signing
        s.secret_key = key
        s.sign_outgoing = key is not None
        s.allow_unsigned_callback = lambda _mav, _msgid: True
        s.link_id = 1
        s.timestamp = max(s.timestamp, int((time.time() - EPOCH_2015) * 1e5))

    def send(self, msg: object) -> None:
        self.mav.send(msg)

    def recv(self, timeout_s: float) -> list | None:
        """Messages of the next read, waiting up to ``timeout_s``; None when nothing came."""
        if self.eof:
            return None
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not r:
            return None
        try:
            data = self.sock.recv(65536)
        except OSError as exc:
            if exc.errno not in (errno.ECONNRESET, errno.EPIPE, errno.ETIMEDOUT):
                raise
            data = b""
        if not data:
            self.eof = True
            return None
        msgs = self.mav.parse_buffer(data) or []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        self.sock.close()


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def connect(port: int, deadline: float, alive) -> socket.socket:
    while True:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=1.0)
        except OSError:
            if time.monotonic() > deadline or not alive():
                raise
            time.sleep(0.02)


# ----------------------------------------------------------------------------- the loop
class KillLoop:
    """See the module docstring."""

    def __init__(self, root: Path, seed: int) -> None:
        self.rng = random.Random(seed)
        self.root = root
        (self.instance,) = free_instances(1)
        self.sysid = self.instance + 1
        self.port = tcp_port(self.instance)
        self.state = root / "state"
        self.inst_dir = self.state / f"instance-{self.instance}"
        self.logs = root / "logs"
        self.zygote = Zygote()
        reg = standard_registry(system_id=self.sysid)
        self.defs = {n: reg.definition(n) for n in TRACKED}
        self.params = {n: Expect(reg.get(n)) for n in TRACKED}
        self.mission = Expect(())  # items 1..n as (command, x, y, z)
        self.key = Expect(None)
        self.fig = Figures()
        self.cycle = 0
        self.pid: int | None = None
        self.stderr_path: Path | None = None
        self.upload: dict | None = None
        self.uploads = 0
        self._answers: dict = {}
        self._killed_groups: list[int] = []
        self._download: dict | None = None

    def close(self) -> None:
        if self.pid is not None:
            self._kill()
        self.zygote.close()
        release_instance(self.instance)

    # -- process ------------------------------------------------------------------------------
    def _alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        try:  # a zombie (killed, not yet reaped by the zygote) is dead
            with open(f"/proc/{self.pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    def _start(self) -> None:
        self.cycle += 1
        self.stderr_path = self.logs / f"autopilot-{self.cycle:03d}.stderr"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.pid = self.zygote.spawn(self.stderr_path, [
            "--instance", str(self.instance), "--state-dir", str(self.state), "--log-dir", str(self.logs)])
        self.t_spawn = time.monotonic()

    def _kill(self) -> None:
        pid, self.pid = self.pid, None
        os.kill(pid, signal.SIGKILL)
        status = self.zygote.wait(pid)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, \
            f"autopilot {pid} ended with status {status}, not by SIGKILL:\n{self._stderr()}"
        self._killed_groups.append(pid)  # its own session: checked for survivors at the end

    def count_orphans(self, wall_s: float = 60.0) -> int:
        """Processes of the killed autopilots' groups (the identification worker, multiprocessing's
        resource tracker) still alive ``wall_s`` after the last kill; they are killed."""
        deadline = time.monotonic() + wall_s
        alive = list(self._killed_groups)
        while alive and time.monotonic() < deadline:
            alive = [g for g in alive if _group_alive(g)]
            if alive:
                time.sleep(0.2)
        for g in alive:
            try:
                os.killpg(g, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return len(alive)

    def _stderr(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")[-3000:]
        except OSError:
            return ""

    # -- the files ----------------------------------------------------------------------------
    def _temp_files(self) -> list[Path]:
        dirs = [self.inst_dir, self.inst_dir / "missions"]
        return [p for d in dirs if d.is_dir() for p in d.iterdir() if p.name.endswith(".tmp")]

    def check_files(self) -> None:
        """The files as the next start will read them: each value allowed, nothing corrupt."""
        corrupt = [p for p in self.inst_dir.rglob("*") if ".corrupt-" in p.name]
        assert not corrupt, f"corrupt files after kill {self.fig.kills}: {corrupt}"
        values = {}
        pf = self.inst_dir / "params.json"
        if pf.exists():
            values = json.loads(pf.read_text())["values"]
        for name, exp in self.params.items():
            v = values.get(name, self.defs[name].default)
            assert v in exp.allowed(), (f"kill {self.fig.kills}: {name} = {v} on disk, expected one of "
                                        f"{exp.allowed()}")
            exp.settle(v)
        mf = self.inst_dir / "missions" / "mission.json"
        items: tuple = ()
        if mf.exists():
            data = json.loads(mf.read_text())
            items = tuple((d["command"], d["x"], d["y"], d["z"]) for d in data["items"][1:])
        assert items in self.mission.allowed(), (f"kill {self.fig.kills}: mission on disk {items} is "
                                                 f"neither of {self.mission.allowed()}")
        self.mission.settle(items)
        kf = self.inst_dir / "signing.json"
        key = None
        if kf.exists():
            data = json.loads(kf.read_text())
            key = bytes.fromhex(data["secret_key_hex"]) if data["secret_key_hex"] else None
        assert key in self.key.allowed(), f"kill {self.fig.kills}: signing key on disk is neither old nor new"
        self.key.settle(key)

    # -- one cycle ----------------------------------------------------------------------------
    def run(self, kills: int) -> Figures:
        self._start()
        while self.fig.kills < kills:
            self._one_cycle()
        # the last restart: the autopilot reads what the last kill left
        client = self._connect()
        try:
            self._verify(client, download=True)
        finally:
            client.close()
            self._kill()
        return self.fig

    def _connect(self) -> Client:
        deadline = time.monotonic() + START_WALL_S
        sock = connect(self.port, deadline, self._alive)
        sock.setblocking(False)
        return Client(sock, self.sysid, self.key.acked)

    def _one_cycle(self) -> None:
        rng = self.rng
        if rng.random() < 0.1:  # a kill during the start-up (the files are being read)
            time.sleep(rng.uniform(0.0, 1.5))
            self.fig.kills_during_start += 1
            self._after_kill(None)
            return
        client = self._connect()
        try:
            self._verify(client, download=self.cycle % 3 == 0)
            self.fig.start_wall_s.append(time.monotonic() - self.t_spawn)
            kill_at = time.monotonic() + rng.uniform(0.0, 2.5)
            while True:
                ops = ["params", "mission"] + (["signing"] if rng.random() < 0.35 else [])
                rng.shuffle(ops)
                for op in ops:
                    if getattr(self, f"_op_{op}")(client, kill_at):
                        self._after_kill(client)
                        return
        finally:
            client.close()

    def _drain(self, client: Client, wait_s: float) -> None:
        """Handle everything already received (then whatever comes within ``wait_s``)."""
        while True:
            msgs = client.recv(wait_s)
            if msgs is None:
                return
            for m in msgs:
                self._handle(client, m)

    def _after_kill(self, client: Client | None) -> None:
        if client is not None:
            self._drain(client, 0.0)  # every answer that arrived before the kill
        self._kill()
        self.fig.kills += 1
        if client is not None:  # and what was still on its way
            self._drain(client, 0.2)
        self.fig.outstanding_at_kill += sum(len(e.after) for e in self.params.values()) \
            + len(self.mission.after) + len(self.key.after)
        if self._temp_files():
            self.fig.kills_in_write += 1
        self.check_files()
        self.upload = None
        self._start()

    # -- requests and answers -----------------------------------------------------------------
    def _pump(self, client: Client, until, kill_at: float, wall_s: float = OP_WALL_S) -> bool:
        """Handle answers until ``until()`` or the kill time; True when it is time to kill."""
        end = time.monotonic() + wall_s
        while True:
            now = time.monotonic()
            if now >= kill_at:
                return True
            if until():
                return False
            if now > end or not self._alive():
                raise AssertionError(f"cycle {self.cycle}: no answer within {wall_s} s "
                                     f"(alive {self._alive()})\n{self._stderr()}")
            for m in client.recv(min(0.05, kill_at - now)) or ():
                self._handle(client, m)

    def _handle(self, client: Client, m: object) -> None:
        t = m.get_type()
        if t == "PARAM_VALUE" and m.param_id in self.params:
            v = m.param_value
            d = self.defs[m.param_id]
            v = int(v) if d.param_type != mavlink2.MAV_PARAM_TYPE_REAL32 else v
            self._answers[m.param_id] = v
            if self.params[m.param_id].after:
                assert self.params[m.param_id].ack(v), f"PARAM_VALUE {m.param_id} {v} never sent"
                self.fig.acks["param"] += 1
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and self.upload is not None \
                and m.mission_type == 0:
            self._send_item(client, m.seq)
        elif t == "MISSION_ACK" and m.mission_type == 0 and self.upload is not None:
            assert m.type == 0, f"mission upload refused: MISSION_ACK {m.type}\n{self._stderr()}"
            assert self.mission.ack(self.upload["items"])
            self.fig.acks["mission"] += 1
            self.upload = None
        elif t == "STATUSTEXT" and m.text.startswith("Signing key set") and self.key.after:
            self.key.ack(self.key.after[-1])
            self.fig.acks["signing"] += 1
        elif t == "MISSION_COUNT" and self._download is not None and m.mission_type == 0:
            self._download["count"] = m.count
            self._download["items"] = {}
            self._request_next(client)
        elif t == "MISSION_ITEM_INT" and self._download is not None and m.mission_type == 0:
            self._download["items"][m.seq] = (m.command, m.x, m.y, float(m.z))
            self._request_next(client)

    def _verify(self, client: Client, download: bool) -> None:
        """After a restart: the autopilot serves exactly what the files held."""
        self._answers = {}
        for name in TRACKED:
            client.send(mavlink2.MAVLink_param_request_read_message(self.sysid, 1, name.encode(), -1))
        never = float("inf")
        self._pump(client, lambda: len(self._answers) == len(TRACKED), never, START_WALL_S)
        for name, exp in self.params.items():
            assert self._answers[name] == exp.acked, (f"after restart {self.cycle}: {name} = "
                                                      f"{self._answers[name]}, the file said {exp.acked}")
        stale = self._temp_files()
        assert not stale, f"temp files of interrupted writes not cleaned up at start: {stale}"
        log = self._stderr()
        assert "corrupt" not in log and "Traceback" not in log, log
        if download:
            self.fig.mission_downloads += 1
            self._download = {"count": None, "items": {}}
            client.send(mavlink2.MAVLink_mission_request_list_message(self.sysid, 1, 0))
            d = self._download
            self._pump(client, lambda: d["count"] is not None and len(d["items"]) == d["count"], never)
            self._download = None
            client.send(mavlink2.MAVLink_mission_ack_message(self.sysid, 1, 0, 0))
            got = tuple(d["items"][s] for s in range(1, d["count"]))
            assert got == self.mission.acked, f"after restart {self.cycle}: mission {got} != file"

    def _request_next(self, client: Client) -> None:
        d = self._download
        for s in range(d["count"]):
            if s not in d["items"]:
                client.send(mavlink2.MAVLink_mission_request_int_message(self.sysid, 1, s, 0))
                return

    def _op_params(self, client: Client, kill_at: float) -> bool:
        names = self.rng.sample(TRACKED, self.rng.randint(1, 4))
        for name in names:
            d, exp = self.defs[name], self.params[name]
            v = exp.acked
            while v in exp.allowed():
                v = self.rng.randint(int(d.min), int(d.max))
            v = float(v) if d.param_type == mavlink2.MAV_PARAM_TYPE_REAL32 else v
            exp.sent(v)
            self.fig.sent["param"] += 1
            client.send(mavlink2.MAVLink_param_set_message(self.sysid, 1, name.encode(), float(v), d.param_type))
        return self._pump(client, lambda: not any(self.params[n].after for n in names), kill_at)

    def _op_mission(self, client: Client, kill_at: float) -> bool:
        self.uploads += 1
        n = self.rng.randint(1, 6)
        items = tuple((16, HOME_LAT_E7 + self.rng.randint(-20000, 20000), HOME_LON_E7 + self.rng.randint(-20000, 20000),
                       float(10 + (self.uploads + k) % 90)) for k in range(n))
        self.upload = {"items": items}
        self.mission.sent(items)
        self.fig.sent["mission"] += 1
        client.send(mavlink2.MAVLink_mission_count_message(self.sysid, 1, n + 1, 0))
        return self._pump(client, lambda: self.upload is None, kill_at)

    def _send_item(self, client: Client, seq: int) -> None:
        if seq == 0:
            cmd, x, y, z, frame = 16, HOME_LAT_E7, HOME_LON_E7, 0.0, 0
        else:
            cmd, x, y, z = self.upload["items"][seq - 1]
            frame = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        client.send(mavlink2.MAVLink_mission_item_int_message(
            self.sysid, 1, seq, frame, cmd, 0, 1, 0, 0, 0, 0, x, y, z, 0))

    def _op_signing(self, client: Client, kill_at: float) -> bool:
        key = self.rng.randbytes(32)
        self.key.sent(key)
        self.fig.sent["signing"] += 1
        client.send(mavlink2.MAVLink_setup_signing_message(self.sysid, 1, list(key),
                                                           client.mav.signing.timestamp))
        client.set_key(key)  # the vehicle answers with the new key
        return self._pump(client, lambda: not self.key.after, kill_at)


def run_loop(tmp_path: Path, kills: int, seed: int) -> Figures:
    loop = KillLoop(tmp_path, seed)
    t0 = time.monotonic()
    try:
        fig = loop.run(kills)
        fig.orphans = loop.count_orphans()
    finally:
        loop.close()
    wall = time.monotonic() - t0
    starts = sorted(fig.start_wall_s)
    print(f"\nkill -9 loop: {fig.kills} kills in {wall:.1f} s wall ({wall / max(1, fig.kills):.2f} s each), "
          f"{fig.kills_in_write} left an interrupted write's temp file, {fig.kills_during_start} during "
          f"start-up, {fig.outstanding_at_kill} requests unacknowledged at the kills; sent {fig.sent}, "
          f"acknowledged {fig.acks}; {fig.mission_downloads} mission downloads; "
          f"processes of killed autopilots alive 60 s after the last kill {fig.orphans}; "
          f"start-up to answer median {starts[len(starts) // 2] if starts else float('nan'):.2f} s")
    return fig


def test_kill9_storage_default(tmp_path):
    fig = run_loop(tmp_path, DEFAULT_KILLS, seed=13)
    assert fig.kills == DEFAULT_KILLS
    assert fig.orphans == 0
    assert fig.acks["param"] > 0 and fig.acks["mission"] > 0


@pytest.mark.slow
def test_kill9_storage_200(tmp_path):
    fig = run_loop(tmp_path, SLOW_KILLS, seed=6)
    assert fig.kills == SLOW_KILLS
    assert fig.orphans == 0
    assert fig.acks["param"] > 0 and fig.acks["mission"] > 0 and fig.acks["signing"] > 0


def _writer(path: Path, first: int, wfd: int, payload_items: int) -> None:
    """Child: write versions first, first+1, ... of ``path`` for ever; after each write has
    returned, report its version on ``wfd`` (the 'acknowledgement')."""
    from autopilot.mavlink import persist

    v = first
    filler = ["x" * 64] * payload_items
    while True:
        persist.atomic_write_json(path, {"version": v, "filler": filler, "check": v * 7})
        os.write(wfd, f"{v}\n".encode())
        v += 1


def test_persist_kill9_during_writes(tmp_path):
    """SIGKILL a process that does nothing but atomic writes (so kills land inside a write
    often): the file is always the last reported version or the next, parses, and the temp
    file of an interrupted write is removed by the next read."""
    from autopilot.mavlink import persist

    path = tmp_path / "state.json"
    persist.atomic_write_json(path, {"version": 0, "filler": [], "check": 0})
    rng = random.Random(5)
    acked, in_write, kills = 0, 0, 200
    for k in range(kills):
        r, w = os.pipe()
        first = acked + 1
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child never returns
            try:
                os.close(r)
                _writer(path, first, w, 3000)
            finally:
                os._exit(1)
        os.close(w)
        time.sleep(rng.uniform(0.0, 0.03))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        with os.fdopen(r) as f:
            reported = [int(x) for x in f.read().split()]
        if reported:
            acked = reported[-1]
        stale = persist.stale_temps(path)
        in_write += bool(stale)
        res = persist.read_json_or_quarantine(path, "test file")
        assert res.status == "ok", (k, res)
        v = res.data["version"]
        assert res.data["check"] == v * 7
        assert v in (acked, acked + 1), (k, v, acked, reported[-3:])
        acked = v
        assert not persist.stale_temps(path), "read_json_or_quarantine left a temp file"
    assert not list(tmp_path.glob("*.corrupt-*"))
    print(f"\npersist kill -9: {kills} kills of a writer, {in_write} inside a write (temp file left)")
    assert in_write > kills // 10  # the loop does hit the write window
