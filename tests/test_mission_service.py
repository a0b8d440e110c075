"""Mission protocol core: upload/download/clear/set-current for mission, fence and rally,
retries, timeouts, rejections that keep the stored lists, legacy messages, persistence.

All traffic crosses real MAVLink 2 bytes (packed by the sender, parsed by the receiver).
"""

from __future__ import annotations

import json
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink.mission import (
    ACCEPTED,
    ALL_TYPES,
    DENIED,
    DO_CHANGE_SPEED,
    DO_JUMP,
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    INVALID_PARAM1,
    INVALID_PARAM5_X,
    INVALID_PARAM6_Y,
    INVALID_SEQUENCE,
    MISSION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    NO_SPACE,
    OPERATION_CANCELLED,
    RALLY,
    RALLY_POINT,
    UNSUPPORTED,
    UNSUPPORTED_FRAME,
    MissionItem,
    MissionService,
    MissionStorage,
    MissionStore,
)
from autopilot.mavlink.wire import join_statustexts

SYSID = 2
GCS = (255, 190)
OTHER_GCS = (254, 191)
LAT0, LON0 = 42.3601, -71.0942

MAV_CMD_DO_SET_SERVO = mavlink2.MAV_CMD_DO_SET_SERVO
MAV_FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED


class Wire:
    """GCS <-> vehicle through packed MAVLink 2 bytes and fresh parsers on each side."""

    def __init__(self, vehicle_mav, gcs=GCS):
        self.gcs = mavlink2.MAVLink(None, srcSystem=gcs[0], srcComponent=gcs[1])
        self.vehicle = vehicle_mav
        self._at_vehicle = mavlink2.MAVLink(None)
        self._at_gcs = mavlink2.MAVLink(None)

    def up(self, msg):
        out = self._at_vehicle.parse_buffer(msg.pack(self.gcs)) or []
        assert len(out) == 1
        return out[0]

    def down(self, msgs):
        out = []
        for m in msgs:
            out.extend(self._at_gcs.parse_buffer(m.pack(self.vehicle)) or [])
        return out


class Client:
    """A scripted GCS: uploads and downloads like QGC/MAVProxy/MAVSDK would.

    ``answers``: the request messages it replies to; ``reply``: "int" (MISSION_ITEM_INT) or
    "float" (legacy MISSION_ITEM); ``drop(msg)`` -> True loses a vehicle message.
    """

    def __init__(self, service, gcs=GCS, answers=("MISSION_REQUEST", "MISSION_REQUEST_INT"),
                 reply="int"):
        self.svc = service
        self.wire = Wire(service.mav, gcs)
        self.gcs_id = gcs
        self.answers = answers
        self.reply = reply
        self.t = 0.0
        self.seen = []  # everything the vehicle sent to us

    def send(self, msg):
        out = self.wire.down(self.svc.handle(self.wire.up(msg), self.t))
        self.seen.extend(out)
        return out

    def tick(self, dt=0.1):
        self.t += dt
        out = self.wire.down(self.svc.tick(self.t))
        self.seen.extend(out)
        return out

    def item_msg(self, item, seq=None):
        item = item if seq is None else item.with_changes(seq=seq)
        if self.reply == "int":
            return item.to_item_int(self.wire.gcs, SYSID, 1)
        return item.to_item_float(self.wire.gcs, SYSID, 1)

    def upload(self, items, mission_type=MISSION, drop=None, mutate=None, limit_s=30.0,
               count=None):
        """Run an upload to completion; returns the final MISSION_ACK (or None)."""
        n = len(items) if count is None else count
        pending = self.send(self.wire.gcs.mission_count_encode(SYSID, 1, n, mission_type))
        t_end = self.t + limit_s
        while self.t < t_end:
            if not pending:
                pending = self.tick()
                continue
            msg = pending.pop(0)
            if drop is not None and drop(msg):
                continue
            mtype = msg.get_type()
            if mtype == "MISSION_ACK" and msg.mission_type == mission_type:
                return msg
            if mtype in ("MISSION_REQUEST", "MISSION_REQUEST_INT") and mtype in self.answers:
                assert (msg.target_system, msg.target_component) == self.gcs_id
                item = items[msg.seq]
                out = self.item_msg(item)
                if mutate is not None:
                    out = mutate(msg.seq, item, out)
                    if out is None:
                        continue
                pending.extend(self.send(out))
        return None

    def download(self, mission_type=MISSION, request="int"):
        count = self.send(self.wire.gcs.mission_request_list_encode(SYSID, 1, mission_type))
        assert [m.get_type() for m in count] == ["MISSION_COUNT"]
        assert (count[0].target_system, count[0].target_component) == self.gcs_id
        items = []
        for seq in range(count[0].count):
            enc = (self.wire.gcs.mission_request_int_encode if request == "int"
                   else self.wire.gcs.mission_request_encode)
            reply = self.send(enc(SYSID, 1, seq, mission_type))
            assert len(reply) == 1, reply
            want = "MISSION_ITEM_INT" if request == "int" else "MISSION_ITEM"
            assert reply[0].get_type() == want
            assert reply[0].seq == seq and reply[0].mission_type == mission_type
            items.append(MissionItem.from_message(reply[0]))
        self.send(self.wire.gcs.mission_ack_encode(SYSID, 1, ACCEPTED, mission_type))
        return items


def wp(seq, dlat=0.0, dlon=0.0, alt=25.0, **kw):
    return MissionItem.at(seq, NAV_WAYPOINT, LAT0 + dlat, LON0 + dlon, alt, **kw)


def mission_a():
    return [
        MissionItem.at(0, NAV_WAYPOINT, LAT0, LON0, 6.5, frame=FRAME_GLOBAL),  # home slot
        MissionItem.at(1, NAV_TAKEOFF, 0.0, 0.0, 20.0),
        MissionItem(2, FRAME_MISSION, DO_CHANGE_SPEED, param1=1, param2=4.0, param3=-1,
                    z=math.nan),
        wp(3, 0.0007, -0.0008, param1=2.0, param2=1.5, param4=math.nan),
        MissionItem.at(4, NAV_LOITER_TIME, LAT0 + 0.0007, LON0 + 0.0017, 30.0, param1=10),
        MissionItem(5, FRAME_MISSION, DO_JUMP, param1=3, param2=1),
        MissionItem(6, FRAME_MISSION, mavlink2.MAV_CMD_CONDITION_YAW, param1=270, param2=30),
        MissionItem(7, FRAME_MISSION, mavlink2.MAV_CMD_CONDITION_DELAY, param1=3),
        MissionItem(8, FRAME_MISSION, NAV_RETURN_TO_LAUNCH),
    ]


def mission_b():
    return [MissionItem.at(0, NAV_WAYPOINT, LAT0, LON0, 6.5, frame=FRAME_GLOBAL),
            MissionItem.at(1, NAV_TAKEOFF, 0.0, 0.0, 15.0),
            wp(2, -0.001, 0.001),
            MissionItem.at(3, NAV_LAND, LAT0, LON0, 0.0)]


def fence_a():
    corners = [(0.0014, -0.0018), (0.0014, 0.0032), (-0.0011, 0.0032), (-0.0011, -0.0018)]
    items = [MissionItem.at(i, FENCE_POLYGON_INCLUSION, LAT0 + a, LON0 + b, 0.0,
                            frame=FRAME_GLOBAL, param1=4, mission_type=FENCE)
             for i, (a, b) in enumerate(corners)]
    items.append(MissionItem.at(4, FENCE_CIRCLE_EXCLUSION, LAT0 + 0.0003, LON0 + 0.001, 0.0,
                                frame=FRAME_GLOBAL, param1=15.0, mission_type=FENCE))
    items.append(MissionItem.at(5, FENCE_RETURN_POINT, LAT0, LON0 + 0.0005, 30.0,
                                frame=FRAME_GLOBAL_RELATIVE_ALT, mission_type=FENCE))
    return items


def rally_a():
    return [MissionItem.at(i, RALLY_POINT, LAT0 + d, LON0 - d, 20.0 + i,
                           frame=FRAME_GLOBAL_RELATIVE_ALT, mission_type=RALLY)
            for i, d in enumerate((0.0011, -0.0008, 0.0004))]


LISTS = {MISSION: mission_a, FENCE: fence_a, RALLY: rally_a}


@pytest.fixture
def store():
    return MissionStore()


@pytest.fixture
def service(store):
    return MissionService(store, system_id=SYSID, component_id=1)


@pytest.fixture
def client(service):
    return Client(service)


def of_type(msgs, mtype):
    return [m for m in msgs if m.get_type() == mtype]


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mission_type", [MISSION, FENCE, RALLY])
def test_upload_then_download_round_trips_every_type(store, client, mission_type):
    items = LISTS[mission_type]()
    ack = client.upload(items, mission_type)
    assert ack is not None and ack.type == ACCEPTED
    assert (ack.target_system, ack.target_component) == GCS
    assert store.items(mission_type) == tuple(items)
    got = client.download(mission_type)
    if mission_type == MISSION:  # current flag marks the current item on download
        assert got[1].current == 1
        got = [g.with_changes(current=0) for g in got]
    assert got == items
    assert join_statustexts(client.seen) == []


def test_the_three_lists_are_independent(store, client):
    for t, make in LISTS.items():
        assert client.upload(make(), t).type == ACCEPTED
    for t, make in LISTS.items():
        assert store.items(t) == tuple(make())


def test_default_upload_requests_are_legacy_mission_request_like_ardupilot(client):
    """MAVProxy's wp module answers only MISSION_REQUEST during an upload."""
    mavproxy = Client(client.svc, answers=("MISSION_REQUEST",), reply="int")
    ack = mavproxy.upload(mission_a())
    assert ack.type == ACCEPTED
    assert of_type(mavproxy.seen, "MISSION_REQUEST_INT") == []
    assert len(of_type(mavproxy.seen, "MISSION_REQUEST")) == len(mission_a())


def test_client_answering_only_request_int_gets_there_by_retry(store, service):
    px4_style = Client(service, answers=("MISSION_REQUEST_INT",))
    ack = px4_style.upload(mission_b())
    assert ack.type == ACCEPTED and store.items(MISSION) == tuple(mission_b())
    # after the first answered MISSION_REQUEST_INT the vehicle keeps using it
    requests = [m for m in px4_style.seen if m.get_type().startswith("MISSION_REQUEST")]
    assert [m.get_type() for m in requests[:2]] == ["MISSION_REQUEST", "MISSION_REQUEST_INT"]
    assert all(m.get_type() == "MISSION_REQUEST_INT" for m in requests[2:])


def test_mavsdk_style_unsupported_nack_switches_to_request_int(store, service):
    c = Client(service, answers=("MISSION_REQUEST_INT",))
    c.send(c.wire.gcs.mission_count_encode(SYSID, 1, len(mission_b()), MISSION))
    assert of_type(c.seen, "MISSION_REQUEST")[0].seq == 0
    out = c.send(c.wire.gcs.mission_ack_encode(SYSID, 1, UNSUPPORTED, MISSION))
    assert [m.get_type() for m in out] == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    items = mission_b()
    for seq in range(len(items)):
        out = c.send(c.item_msg(items[seq]))
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == ACCEPTED


def test_upload_request_int_option_uses_request_int(store):
    svc = MissionService(store, system_id=SYSID, upload_request="int")
    c = Client(svc, answers=("MISSION_REQUEST_INT",))
    assert c.upload(mission_b()).type == ACCEPTED
    assert of_type(c.seen, "MISSION_REQUEST") == []


def test_legacy_mission_item_replies_are_accepted(store):
    svc = MissionService(store, system_id=SYSID)
    c = Client(svc, reply="float")
    items = mission_a()
    assert c.upload(items).type == ACCEPTED
    for sent, stored in zip(items, store.items(MISSION), strict=True):
        assert stored.command == sent.command and stored.frame == sent.frame
        # float32 degrees carry ~1e-6 deg at these latitudes
        assert abs(stored.x - sent.x) <= 20 and abs(stored.y - sent.y) <= 40
        assert stored.params()[:3] == sent.params()[:3]


def test_legacy_request_download_answers_mission_item_in_degrees(store, client):
    client.upload(mission_a())
    got = client.download(MISSION, request="legacy")
    assert len(got) == len(mission_a())
    raw = of_type(client.seen, "MISSION_ITEM")
    assert raw[3].x == pytest.approx(LAT0 + 0.0007, abs=1e-5)
    assert raw[3].y == pytest.approx(LON0 - 0.0008, abs=1e-5)
    assert raw[5].command == DO_JUMP and raw[5].param1 == 3.0  # no scaling of params


def test_legacy_request_can_be_answered_with_item_int(store):
    svc = MissionService(store, system_id=SYSID, legacy_request_reply="item_int")
    c = Client(svc)
    c.upload(mission_b())
    reply = c.send(c.wire.gcs.mission_request_encode(SYSID, 1, 2, MISSION))
    assert reply[0].get_type() == "MISSION_ITEM_INT" and reply[0].x == mission_b()[2].x


# ------------------------------------------------------------------------------------------
# home at seq 0, clear, count
# ------------------------------------------------------------------------------------------


def test_seq0_reports_the_vehicle_home_not_the_uploaded_one(store, client):
    client.upload(mission_a())
    store.set_home(LAT0 + 0.01, LON0 + 0.01, 12.0)
    got = client.download(MISSION)
    assert got[0].command == NAV_WAYPOINT and got[0].frame == FRAME_GLOBAL
    assert (got[0].x, got[0].y, got[0].z) == (round((LAT0 + 0.01) * 1e7),
                                              round((LON0 + 0.01) * 1e7), 12.0)
    assert got[1:] == [it.with_changes(current=1 if it.seq == 1 else 0)
                       for it in mission_a()[1:]]
    assert store.executable_items()[0].seq == 1


def test_count_of_an_empty_mission_is_one_once_home_is_known(store, client):
    assert client.download(MISSION) == []
    store.set_home(LAT0, LON0, 5.0)
    got = client.download(MISSION)
    assert len(got) == 1 and got[0].z == 5.0
    assert client.download(FENCE) == [] and client.download(RALLY) == []


@pytest.mark.parametrize("mission_type", [MISSION, FENCE, RALLY])
def test_clear_all_clears_one_type(store, client, mission_type):
    for t, make in LISTS.items():
        client.upload(make(), t)
    out = client.send(client.wire.gcs.mission_clear_all_encode(SYSID, 1, mission_type))
    assert [(m.get_type(), m.type, m.mission_type) for m in out] == [
        ("MISSION_ACK", ACCEPTED, mission_type)]
    for t, make in LISTS.items():
        assert store.items(t) == (() if t == mission_type else tuple(make()))


def test_clear_all_with_type_all_clears_everything(store, client):
    for t, make in LISTS.items():
        client.upload(make(), t)
    out = client.send(client.wire.gcs.mission_clear_all_encode(SYSID, 1, ALL_TYPES))
    assert out[0].type == ACCEPTED
    assert all(store.items(t) == () for t in LISTS)


def test_upload_of_zero_items_clears(store, client):
    client.upload(fence_a(), FENCE)
    assert client.upload([], FENCE).type == ACCEPTED
    assert store.items(FENCE) == ()


# ------------------------------------------------------------------------------------------
# set current
# ------------------------------------------------------------------------------------------


def test_mission_set_current_broadcasts_mission_current(store, client):
    client.upload(mission_a())
    out = client.send(client.wire.gcs.mission_set_current_encode(SYSID, 1, 4))
    assert [m.get_type() for m in out] == ["MISSION_CURRENT"]
    assert out[0].seq == 4 and out[0].total == len(mission_a()) - 1
    assert store.current_seq == 4
    assert client.download(MISSION)[4].current == 1


def test_mission_set_current_zero_restarts_at_one(store, client):
    client.upload(mission_a())
    client.send(client.wire.gcs.mission_set_current_encode(SYSID, 1, 5))
    out = client.send(client.wire.gcs.mission_set_current_encode(SYSID, 1, 0))
    assert out[0].seq == 1 and store.current_seq == 1


def test_mission_set_current_out_of_range_says_why(store, client):
    client.upload(mission_b())
    out = client.send(client.wire.gcs.mission_set_current_encode(SYSID, 1, 9))
    assert [m.get_type() for m in out] == ["STATUSTEXT"]
    assert "no mission item 9" in out[0].text and "1..3" in out[0].text
    assert store.current_seq == 1


def test_mission_current_without_mission_reports_no_mission(service):
    msg = Wire(service.mav).down([service.mission_current_message()])[0]
    assert msg.total == 65535 and msg.mission_state == mavlink2.MISSION_STATE_NO_MISSION


# ------------------------------------------------------------------------------------------
# retries, timeouts, rejections: the stored list survives
# ------------------------------------------------------------------------------------------


def test_dropped_request_is_retried_and_upload_completes(store, client):
    dropped = []

    def drop_first_request_for_3(msg):
        if msg.get_type().startswith("MISSION_REQUEST") and msg.seq == 3 and not dropped:
            dropped.append(msg)
            return True
        return False

    ack = client.upload(mission_a(), drop=drop_first_request_for_3)
    assert dropped and ack.type == ACCEPTED
    assert store.items(MISSION) == tuple(mission_a())
    seq3 = [m for m in client.seen if m.get_type().startswith("MISSION_REQUEST") and m.seq == 3]
    assert len(seq3) == 2


def test_dropped_item_is_re_requested(store, client):
    lost = []

    def lose_item_2(seq, item, msg):
        if seq == 2 and not lost:
            lost.append(seq)
            return None
        return msg

    assert client.upload(mission_a(), mutate=lose_item_2).type == ACCEPTED
    assert lost == [2]


def test_timeout_cancels_upload_and_keeps_the_old_mission(store, client):
    client.upload(mission_a())
    silent_after_2 = Client(client.svc)
    ack = silent_after_2.upload(
        mission_b(), drop=lambda m: m.get_type().startswith("MISSION_REQUEST") and m.seq >= 2)
    assert ack.type == OPERATION_CANCELLED
    retries = [m for m in silent_after_2.seen
               if m.get_type().startswith("MISSION_REQUEST") and m.seq == 2]
    assert len(retries) == 1 + client.svc.max_retries
    said = join_statustexts(silent_after_2.seen)
    assert said and "timed out at item 2" in said[0][1]
    assert store.items(MISSION) == tuple(mission_a())
    assert len(client.download(MISSION)) == len(mission_a())


@pytest.mark.parametrize("mission_type", [MISSION, FENCE, RALLY])
def test_wrong_seq_is_rejected_and_keeps_the_old_list(store, client, mission_type):
    old = LISTS[mission_type]()
    client.upload(old, mission_type)
    new = [it.with_changes(z=it.z + 1.0) for it in old]

    def skip_ahead(seq, item, msg):
        return client.item_msg(item, seq=seq + 1) if seq == 1 else msg

    ack = client.upload(new, mission_type, mutate=skip_ahead)
    assert ack.type == INVALID_SEQUENCE
    assert store.items(mission_type) == tuple(old)


def test_duplicate_of_a_received_item_is_ignored(store, client):
    dup = []

    def repeat_previous(seq, item, msg):
        if seq == 3 and not dup:
            dup.append(seq)
            assert client.send(client.item_msg(mission_a()[2])) == []
        return msg

    assert client.upload(mission_a(), mutate=repeat_previous).type == ACCEPTED
    assert store.items(MISSION) == tuple(mission_a())


BAD_ITEMS = [
    (MISSION, 3, MissionItem(3, FRAME_MISSION, MAV_CMD_DO_SET_SERVO, param1=9, param2=1500),
     UNSUPPORTED, "unsupported mission command DO_SET_SERVO"),
    (MISSION, 3, MissionItem(3, MAV_FRAME_LOCAL_NED, NAV_WAYPOINT, x=10, y=5, z=-3),
     UNSUPPORTED_FRAME, "frame 1 not supported"),
    (MISSION, 3, MissionItem(3, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, x=910_000_000,
                             y=0, z=20), INVALID_PARAM5_X, "latitude"),
    (MISSION, 3, MissionItem(3, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, x=0,
                             y=-1_900_000_000, z=20), INVALID_PARAM6_Y, "longitude"),
    (MISSION, 2, MissionItem(2, FRAME_MISSION, DO_CHANGE_SPEED, param1=1, param2=math.nan),
     mavlink2.MAV_MISSION_INVALID_PARAM2, "speed"),
    (MISSION, 5, MissionItem(5, FRAME_MISSION, DO_JUMP, param1=42, param2=1),
     INVALID_PARAM1, "DO_JUMP at 5 targets 42"),
    (MISSION, 3, MissionItem.at(3, RALLY_POINT, LAT0, LON0, 20.0),
     UNSUPPORTED, "unsupported mission command NAV_RALLY_POINT"),
    (FENCE, 2, MissionItem.at(2, FENCE_POLYGON_INCLUSION, LAT0, LON0, 0.0, frame=FRAME_GLOBAL,
                              param1=3, mission_type=FENCE),
     INVALID_PARAM1, "polygon at 0 needs 4"),
    (FENCE, 4, MissionItem.at(4, mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, LAT0, LON0, 0.0,
                              frame=FRAME_GLOBAL, param1=0.0, mission_type=FENCE),
     INVALID_PARAM1, "circle radius"),
    (RALLY, 1, MissionItem.at(1, NAV_WAYPOINT, LAT0, LON0, 20.0, mission_type=RALLY),
     UNSUPPORTED, "unsupported rally command NAV_WAYPOINT"),
]


@pytest.mark.parametrize("mission_type, seq, bad, result, text", BAD_ITEMS)
def test_malformed_upload_is_rejected_with_result_and_old_list_kept(
        store, client, mission_type, seq, bad, result, text):
    old = LISTS[mission_type]()
    client.upload(old, mission_type)
    new = list(old)
    new[seq] = bad
    ack = client.upload(new, mission_type)
    assert ack.type == result
    said = join_statustexts(client.seen)
    assert said and text in said[-1][1]
    assert store.items(mission_type) == tuple(old)
    assert client.download(mission_type)[seq].with_changes(current=0) == old[seq]


def test_long_rejection_text_is_sent_as_statustext_chunks(store, client):
    bad = mission_b()
    bad[2] = MissionItem.at(2, RALLY_POINT, LAT0, LON0, 20.0)
    client.upload(bad)
    chunks = of_type(client.seen, "STATUSTEXT")
    assert len(chunks) >= 2
    assert len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    assert join_statustexts(chunks) == [(
        mavlink2.MAV_SEVERITY_WARNING,
        "mission upload rejected: item 2: unsupported mission command NAV_RALLY_POINT")]


def test_count_over_the_limit_is_no_space(store, client):
    client.upload(rally_a(), RALLY)
    ack = client.upload(rally_a(), RALLY, count=store.max_items[RALLY] + 1)
    assert ack.type == NO_SPACE
    assert "only 50 items" in join_statustexts(client.seen)[-1][1]
    assert store.items(RALLY) == tuple(rally_a())


def test_client_cancel_drops_the_upload(store, client):
    client.upload(mission_a())
    c = Client(client.svc)
    c.send(c.wire.gcs.mission_count_encode(SYSID, 1, 4, MISSION))
    c.send(c.item_msg(mission_b()[0]))
    assert c.send(c.wire.gcs.mission_ack_encode(SYSID, 1, OPERATION_CANCELLED, MISSION)) == []
    assert not client.svc.uploading(MISSION)
    assert store.items(MISSION) == tuple(mission_a())
    assert c.tick(5.0) == []  # no retries for a cancelled upload


def test_second_gcs_is_denied_while_an_upload_runs(store, service):
    first, second = Client(service), Client(service, gcs=OTHER_GCS)
    first.send(first.wire.gcs.mission_count_encode(SYSID, 1, 4, MISSION))
    out = second.send(second.wire.gcs.mission_count_encode(SYSID, 1, 2, MISSION))
    assert [(m.get_type(), m.type) for m in out] == [("MISSION_ACK", DENIED)]
    assert (out[0].target_system, out[0].target_component) == OTHER_GCS
    out = second.send(second.wire.gcs.mission_request_list_encode(SYSID, 1, MISSION))
    assert out[0].type == DENIED
    # an item from the wrong peer is denied and does not disturb the upload
    out = second.send(second.item_msg(mission_b()[0]))
    assert out[0].type == DENIED
    items = mission_b()
    for it in items:
        out = first.send(first.item_msg(it))
    assert out[0].type == ACCEPTED and store.items(MISSION) == tuple(items)


def test_same_gcs_restarting_its_upload_is_allowed(store, client):
    client.send(client.wire.gcs.mission_count_encode(SYSID, 1, 9, MISSION))
    assert client.upload(mission_b()).type == ACCEPTED
    assert store.items(MISSION) == tuple(mission_b())


def test_unsupported_mission_type_is_refused(client):
    out = client.send(client.wire.gcs.mission_request_list_encode(SYSID, 1, 7))
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == UNSUPPORTED


def test_messages_for_another_vehicle_are_ignored(store, client):
    assert client.send(client.wire.gcs.mission_count_encode(SYSID + 1, 1, 3, MISSION)) == []
    assert client.send(client.wire.gcs.mission_clear_all_encode(SYSID + 1, 1, MISSION)) == []
    assert not client.svc.uploading(MISSION)


def test_request_beyond_count_is_invalid_sequence(client):
    client.upload(rally_a(), RALLY)
    out = client.send(client.wire.gcs.mission_request_int_encode(SYSID, 1, 3, RALLY))
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == INVALID_SEQUENCE


def test_partial_write_replaces_one_item(store, client):
    """MAVProxy 'wp move' uses MISSION_WRITE_PARTIAL_LIST."""
    client.upload(mission_b())
    moved = wp(2, 0.002, 0.002)
    out = client.send(client.wire.gcs.mission_write_partial_list_encode(SYSID, 1, 2, 2,
                                                                        MISSION))
    assert out[0].get_type() == "MISSION_REQUEST" and out[0].seq == 2
    out = client.send(client.item_msg(moved))
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == ACCEPTED
    expected = list(mission_b())
    expected[2] = moved
    assert store.items(MISSION) == tuple(expected)


# ------------------------------------------------------------------------------------------
# QGroundControl connect sequence and persistence
# ------------------------------------------------------------------------------------------


def test_qgc_connect_sequence_downloads_mission_fence_and_rally(store, client):
    for t, make in LISTS.items():
        client.upload(make(), t)
    store.set_home(LAT0, LON0, 6.5)
    for t, make in LISTS.items():
        got = [g.with_changes(current=0) for g in client.download(t, request="int")]
        assert got == make()
    assert not any(client.svc.uploading(t) for t in LISTS)


def test_missions_persist_per_type_and_restore(tmp_path, store, client):
    storage = MissionStorage(tmp_path / "inst1")
    storage.attach(store)
    for t, make in LISTS.items():
        client.upload(make(), t)
    data = json.loads((tmp_path / "inst1" / "mission.json").read_text())
    assert data["format"] == "xcell-mission" and len(data["items"]) == len(mission_a())
    # a failed upload does not touch the files
    before = (tmp_path / "inst1" / "fence.json").read_text()
    bad = fence_a()
    bad[2] = bad[2].with_changes(param1=3)
    client.upload(bad, FENCE)
    assert (tmp_path / "inst1" / "fence.json").read_text() == before

    restored = MissionStore()
    results = MissionStorage(tmp_path / "inst1").load_into(restored)
    assert {t: r.status for t, r in results.items()} == {MISSION: "ok", FENCE: "ok",
                                                         RALLY: "ok"}
    for t, make in LISTS.items():
        assert restored.items(t) == tuple(make())


@pytest.mark.parametrize("content", [
    '{"format": "xcell-mission", "version": 1, "mission_type": 1, "items": [',
    json.dumps({"format": "xcell-mission", "version": 1, "mission_type": 1,
                "items": [fence_a()[0].to_dict()]}),  # polygon of 1 vertex: invalid
    json.dumps({"format": "xcell-mission", "version": 1, "mission_type": 0, "items": []}),
    json.dumps({"format": "xcell-mission", "version": 1, "mission_type": 1,
                "items": [dict(fence_a()[0].to_dict(), x="north")]}),
])
def test_corrupt_mission_file_is_kept_aside_and_that_list_starts_empty(tmp_path, content):
    storage = MissionStorage(tmp_path)
    seed = MissionStore()
    seed.commit(RALLY, rally_a())
    storage.save(seed, RALLY)
    (tmp_path / "fence.json").write_text(content)
    restored = MissionStore()
    results = storage.load_into(restored)
    assert results[FENCE].status == "corrupt"
    assert results[FENCE].moved_to.read_text() == content
    assert not (tmp_path / "fence.json").exists()
    assert restored.items(FENCE) == ()
    assert restored.items(RALLY) == tuple(rally_a())
    assert results[MISSION].status == "missing"
