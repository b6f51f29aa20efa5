"""The recording's channels for Foxglove: JSON with JSON schemas, and a foxglove.SceneUpdate scene,
beside the exact msgpack channels (a short real run: world and agents as processes)."""

import json
import time

import jsonschema
import msgspec
import numpy as np
import pytest

from bus_schemas import keys
from bus_schemas.messages import MESSAGE_TYPES, Plan, WorldState, decode
from coordinator.record import (
    SCENE_TOPIC,
    Recorder,
    json_schema,
    read_trajectories,
    to_json,
)


def foxglove_reads(schema, path="$"):
    """A port of the rules of Foxglove's JSON-schema reader (parseJsonSchema in the open-source
    foxglove/studio and Lichtblick): it throws on anything else, and the channel is then unread."""
    assert schema.get("type") == "object", f"{path}: not an object"
    for name, fs in schema["properties"].items():
        p = f"{path}.{name}"
        t = fs.get("type")
        if t == "string":
            assert fs.get("contentEncoding") in (None, "base64"), p
        elif t in ("boolean", "number", "integer"):
            pass
        elif t == "object":
            foxglove_reads(fs, p)
        elif t == "array":
            items = fs["items"]
            if items.get("type") == "object":
                foxglove_reads(items, p + "[]")
            else:
                assert items.get("type") in ("boolean", "string", "number", "integer"), p
                assert "contentEncoding" not in items, p
        else:
            raise AssertionError(f"{p}: Foxglove cannot type {fs}")


def scene_class(schema_data: bytes):
    """The protobuf class of foxglove.SceneUpdate, built from the schema stored in the file."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.SceneUpdate"))


def read_all(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages())


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_every_schema_is_valid_and_in_the_subset_foxglove_reads(name):
    schema = json_schema(MESSAGE_TYPES[name])
    jsonschema.validators.validator_for(schema).check_schema(schema)
    assert schema["$schema"].endswith("2020-12/schema")
    foxglove_reads(schema)
    # Nothing is lost: every field of the struct is described (in properties or the allOf).
    described = set(schema["properties"]) | {
        k for part in schema.get("allOf", []) for k in part["properties"]
    }
    assert described == set(MESSAGE_TYPES[name].__struct_fields__)


def test_a_short_run_records_json_that_validates_and_a_scene_entity_per_drone(bus, tmp_path):
    path = tmp_path / "run.mcap"
    with bus.client() as session:
        rec = Recorder(session, path)
        bus.world("swap-gap", "--steps", "30")
        bus.agent("cf1", "swap-gap")
        bus.agent("cf2", "swap-gap")
        assert bus.procs["world"].wait(timeout=25) == 0, bus.logs()
        time.sleep(0.3)
        # junk after the run: its msgpack channel keeps it, its JSON channel does not
        session.put(keys.WORLD_STATE, b"\x81\xa1vjunk")
        time.sleep(0.3)
        rec.close()
    assert rec.dropped == 0 and rec.json_skipped == 1
    assert rec.json_written == rec.written - 1 and rec.scene_written > 10

    records = read_all(path)
    by_topic = {}
    for schema, channel, message in records:
        by_topic.setdefault(channel.topic, []).append((schema, channel, message))
    for key in (
        keys.WORLD_MAP,
        keys.WORLD_STATE,
        "ibr/agent/cf1/plan",
        "ibr/agent/cf2/plan",
        "ibr/agent/cf1/status",
        "ibr/agent/cf2/status",
    ):
        raw, js = by_topic[key], by_topic[f"/json/{key}"]
        assert {c.message_encoding for _, c, _ in raw} == {"msgpack"}, key
        assert {(c.message_encoding, s.encoding) for s, c, _ in js} == {("json", "jsonschema")}
        n_junk = 1 if key == keys.WORLD_STATE else 0
        assert len(js) == len(raw) - n_junk > 0, key
        schema = json.loads(js[0][0].data)
        validator = jsonschema.validators.validator_for(schema)(schema)
        raw_by_time = {m.log_time: m.data for _, _, m in raw}
        msg_type = type(decode(raw[0][2].data, MESSAGE_TYPES[schema["title"]], key=key))
        for _, _, m in js:
            doc = json.loads(m.data)
            validator.validate(doc)
            # the same message as its msgpack twin (same stamp), as plain JSON
            twin = decode(raw_by_time[m.log_time], msg_type, key=key)
            assert doc == json.loads(msgspec.json.encode(to_json(twin)))
    _, _, plan_msg = by_topic["/json/ibr/agent/cf1/plan"][-1]
    doc = json.loads(plan_msg.data)
    twin = decode(by_topic["ibr/agent/cf1/plan"][-1][2].data, Plan, key="k")
    assert np.asarray(doc["positions"]).shape == (20, 3), "an Array is a plain nested list"
    assert doc["positions"] == twin.positions.to_numpy("p", (20, 3)).tolist()
    status = json.loads(by_topic["/json/ibr/agent/cf2/status"][-1][2].data)
    assert "model_sha256" not in status, "None is left out (cf2 flies the uniform prior)"

    # The scene: one SceneUpdate per world state; an entity per drone, and the world.
    scenes = by_topic[SCENE_TOPIC]
    assert {(c.message_encoding, s.name, s.encoding) for s, c, _ in scenes} == {
        ("protobuf", "foxglove.SceneUpdate", "protobuf")
    }
    assert len(scenes) == len(by_topic[keys.WORLD_STATE]) - 1
    cls = scene_class(scenes[0][0].data)
    states = {m.log_time: decode(m.data, WorldState, key="k") for _, _, m in raw_states(by_topic)}
    for _, _, m in scenes:
        update = cls.FromString(m.data)
        ids = [e.id for e in update.entities]
        assert sorted(ids) == ["drone/cf1", "drone/cf2", "world"], ids
        st = states[m.log_time]
        for e in update.entities:
            if e.id == "world":
                assert len(e.cubes) == 4 and len(e.lines) == 1 and len(e.lines[0].points) == 24
                continue
            assert e.frame_id == "world" and len(e.spheres) == 1 and e.texts[0].text
            d = next(d for d in st.drones if f"drone/{d.id}" == e.id)
            p = e.spheres[0].pose.position
            assert (p.x, p.y, p.z) == pytest.approx(d.position)
    last = cls.FromString(scenes[-1][2].data)
    for e in last.entities:
        if e.id.startswith("drone/"):
            assert len(e.lines) == 1 and len(e.lines[0].points) == 21, "origin + 20 positions"
            assert len(e.cubes) == 1, "the goal"
    assert {kv.value for e in last.entities for kv in e.metadata if kv.key == "prior"} == {
        "informed",
        "uniform",
    }

    world, ids, pos = read_trajectories(path)
    assert world is not None and world.scenario == "swap-gap" and ids == ["cf1", "cf2"]
    # One row per tick (the world republishes tick 0 while it waits for the first plans).
    assert pos.shape == (len({st.tick for st in states.values()}), 2, 3)


def raw_states(by_topic):
    return [r for r in by_topic[keys.WORLD_STATE] if not r[2].data.startswith(b"\x81\xa1v")]


def test_without_foxglove_the_recording_is_msgpack_only(bus, tmp_path):
    path = tmp_path / "plain.mcap"
    rec = Recorder(bus.router, path, foxglove=False)
    with bus.client() as s:
        s.put(keys.WORLD_STATE, b"x")
        time.sleep(0.3)
    rec.close()
    topics = {c.topic for _, c, _ in read_all(path)}
    assert topics == {keys.WORLD_STATE} and rec.json_written == 0
