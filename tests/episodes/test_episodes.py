"""Tests for adaptigraph.episodes: round trips, foreign files, determinism, every format
rule, atomic writes and lazy reading."""

from __future__ import annotations

import hashlib
import os
import time

import h5py
import numpy as np
import pytest

from adaptigraph.episodes import (Episode, EpisodeFormatError, EpisodeReader, EpisodeWriter, Push,
                                  validate_file, write_episodes)


def make_push(seed: int = 0, frames: int = 3, n: int = 4, m: int = 2, grasp: bool = False) -> Push:
    rng = np.random.default_rng(seed)
    return Push(
        object=rng.normal(size=(frames, n, 3)).astype(np.float32),
        tool=rng.normal(size=(frames, m, 3)).astype(np.float32),
        time=np.linspace(0.0, 0.1 * (frames - 1), frames, dtype=np.float32),
        action=rng.uniform(-0.2, 0.2, size=4).astype(np.float32),
        correspondence=bool(seed % 2 == 0),
        grasp=(np.arange(frames) % 2).astype(np.uint8) if grasp else None,
    )


def make_episode(name: str = "a", pushes: int | tuple = 2, **overrides) -> Episode:
    if isinstance(pushes, int):
        pushes = tuple(make_push(k) for k in range(pushes))
    fields = dict(tool="stick", tool_radius=0.01, pushes=pushes,
                  properties={"stiffness": 0.31, "damping": 2.0}, effects={"table_friction": 0.5},
                  seed=7, extra={"geometry": '{"length": 0.3}'})
    fields.update(overrides)
    return Episode(name=name, **fields)


def replace(group: h5py.Group, name: str, data) -> None:
    del group[name]
    group[name] = data


@pytest.fixture
def valid_file(tmp_path):
    """A writer-made file: episodes "a" and "b", two pushes "00", "01" each."""
    path = tmp_path / "valid.h5"
    write_episodes(path, "rope", "sim/test",
                   [make_episode("a"), make_episode("b", pushes=2, tool="gripper")])
    return path


def assert_same_push(got: Push, want: Push) -> None:
    for name in ("object", "tool", "time", "action"):
        assert getattr(got, name).dtype == np.float32
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    assert got.correspondence is want.correspondence
    if want.grasp is None:
        assert got.grasp is None
    else:
        assert got.grasp.dtype == np.uint8
        np.testing.assert_array_equal(got.grasp, want.grasp)


# --- round trips and foreign files ---------------------------------------------------------

def test_round_trip_preserves_every_field(tmp_path):
    full = make_episode("full", pushes=3)
    bare = make_episode("bare", tool="board", tool_radius=0.05, properties=None,
                        effects=None, seed=None, extra={},
                        pushes=(make_push(3, frames=2, n=1, m=1, grasp=True),))
    path = write_episodes(tmp_path / "rt.h5", "cloth", "sim/unit", [full, bare])
    with EpisodeReader(path) as reader:
        assert (reader.material, reader.source, len(reader)) == ("cloth", "sim/unit", 2)
        assert sorted(reader.names) == ["bare", "full"]
        for want in (full, bare):
            got = reader.read(want.name)
            for name in ("name", "tool", "tool_radius", "properties", "effects", "seed", "extra"):
                assert getattr(got, name) == getattr(want, name), name
            assert len(got.pushes) == len(want.pushes)
            for got_push, want_push in zip(got.pushes, want.pushes):
                assert_same_push(got_push, want_push)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "adaptigraph-episodes" and f.attrs["version"] == 1
        assert list(f["episodes/full/pushes"]) == ["00", "01", "02"]
        assert f["episodes/full"].attrs["properties"] == '{"damping": 2.0, "stiffness": 0.31}'
        assert "properties" not in f["episodes/bare"].attrs and "seed" not in f["episodes/bare"].attrs
        obj = f["episodes/full/pushes/00/object"]
        assert (obj.dtype, obj.compression, obj.compression_opts, obj.shuffle) == \
            (np.float32, "gzip", 4, True)
        assert f["episodes/bare/pushes/00/grasp"].dtype == np.uint8


def test_writer_converts_float64_input_and_pads_wide_push_names(tmp_path):
    push = make_push(0, frames=2, n=1, m=1)
    wide = Push(object=push.object.astype(np.float64), tool=push.tool.astype(np.float64),
                time=[0.0, 0.5], action=[0.1], correspondence=1)
    path = write_episodes(tmp_path / "wide.h5", "box", "sim/unit",
                          [make_episode("w", pushes=101, tool="board"),
                           make_episode("f", pushes=(wide,))])
    with h5py.File(path, "r") as f:
        names = list(f["episodes/w/pushes"])
    assert names[0] == "000" and names[-1] == "100" and len(names) == 101
    with EpisodeReader(path) as reader:
        got = reader.read("f").pushes[0]
        assert got.object.dtype == np.float32 and got.correspondence is True
        np.testing.assert_array_equal(got.time, np.array([0.0, 0.5], np.float32))
        assert len(reader.read("w").pushes) == 101


def test_reads_file_written_by_raw_h5py(tmp_path):
    path = tmp_path / "foreign.h5"
    rng = np.random.default_rng(1)
    objects = [rng.normal(size=(4, 5, 3)) for _ in range(2)]
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "adaptigraph-episodes", "version": np.int32(1),
                        "material": np.bytes_(b"granular"), "source": "measured/rig", "operator": "x"})
        episode = f.create_group("episodes/000042")
        episode.attrs.update({"tool": "board", "tool_radius": np.float32(0.25), "seed": np.uint16(3),
                              "notes": "hand-made", "calibration": np.eye(3)})
        for k, obj in enumerate(objects):
            push = episode.create_group(f"pushes/{k}")
            push["object"] = obj
            push["tool"] = obj[:, :1] + 1.0
            push["time"] = np.array([0.0, 0.1, 0.25, 0.4])
            push["action"] = np.array([0.1, 0.2, 0.3, 0.4], dtype=np.float16)
            push["grasp"] = np.array([False, True, True, False])
            push["colors"] = np.zeros((4, 5), np.uint8)
            push.attrs.update({"correspondence": k, "camera": "left"})
    summary = validate_file(path)
    assert summary == {"file": str(path), "material": "granular", "source": "measured/rig",
                       "episodes": 1, "pushes": 2, "frames": 8}
    with EpisodeReader(path) as reader:
        got = reader.read("000042")
    assert (got.tool, got.seed, got.properties, got.effects) == ("board", 3, None, None)
    assert got.tool_radius == pytest.approx(0.25) and got.extra == {"notes": "hand-made"}
    for k, push in enumerate(got.pushes):
        assert push.object.dtype == np.float32 and push.action.dtype == np.float32
        np.testing.assert_array_equal(push.object, objects[k].astype(np.float32))
        np.testing.assert_array_equal(push.grasp, np.array([0, 1, 1, 0], np.uint8))
        assert push.grasp.dtype == np.uint8 and push.correspondence is bool(k)


# --- determinism -----------------------------------------------------------------------------

def test_identical_input_gives_identical_bytes(tmp_path):
    episodes = [make_episode("a"), make_episode("b", pushes=1)]
    now = int(time.time())
    digests = []
    for name in ("one.h5", "two.h5"):
        path = write_episodes(tmp_path / name, "rope", "sim/test", episodes)
        digests.append(hashlib.sha256(path.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    # Equal hashes within one second prove little if HDF5 stored timestamps: look for any.
    data = (tmp_path / "one.h5").read_bytes()
    for offset in range(4):
        words = np.frombuffer(data[offset:offset + (len(data) - offset) // 4 * 4], dtype="<u4")
        assert np.abs(words.astype(np.int64) - now).min() > 60


# --- every rule: one-line errors naming file, episode and push --------------------------------

def _push(f):
    return f["episodes/b/pushes/01"]


def _set_t1(f):
    for name in ("object", "tool", "time"):
        replace(_push(f), name, _push(f)[name][:1])


BROKEN = {
    "T=1": (_set_t1, "b", "01", "T >= 2"),
    "nan object": (lambda f: _push(f)["object"].__setitem__((1, 0, 2), np.nan), "b", "01",
                   "'object' holds non-finite"),
    "time not increasing": (lambda f: _push(f)["time"].__setitem__(2, 0.1), "b", "01",
                            "strictly increasing"),
    "time length": (lambda f: replace(_push(f), "time", np.arange(4, dtype=np.float32)), "b", "01",
                    "frames"),
    "missing correspondence": (lambda f: _push(f).attrs.__delitem__("correspondence"), "b", "01",
                               "'correspondence' is missing"),
    "correspondence 2": (lambda f: _push(f).attrs.__setitem__("correspondence", 2), "b", "01",
                         "'correspondence' must be a bool"),
    "integer positions": (lambda f: replace(_push(f), "object", np.zeros((3, 4, 3), np.int32)),
                          "b", "01", "'object' has dtype int32"),
    "object not 3-d": (lambda f: replace(_push(f), "tool", np.zeros((3, 2), np.float32)), "b", "01",
                       "'tool' must have shape"),
    "missing action": (lambda f: _push(f).__delitem__("action"), "b", "01", "'action' [A] is missing"),
    "empty action": (lambda f: replace(_push(f), "action", np.zeros(0, np.float32)), "b", "01",
                     "A >= 1"),
    "grasp 2": (lambda f: _push(f).create_dataset("grasp", data=np.full(3, 2, np.uint8)), "b", "01",
                "only 0 and 1"),
    "grasp float": (lambda f: _push(f).create_dataset("grasp", data=np.zeros(3)), "b", "01",
                    "'grasp' has dtype float64"),
    "missing push 01": (lambda f: f["episodes/b/pushes"].move("01", "02"), "b", None,
                        "push 1 is missing"),
    "push named x": (lambda f: f["episodes/b/pushes"].move("01", "x"), "b", None, "decimal digit"),
    "no pushes": (lambda f: [f["episodes/b/pushes"].__delitem__(k) for k in ("00", "01")], "b", None,
                  "at least one"),
    "no pushes group": (lambda f: f["episodes/b"].__delitem__("pushes"), "b", None,
                        "'pushes' is missing"),
    "bad tool": (lambda f: f["episodes/b"].attrs.__setitem__("tool", "hammer"), "b", None,
                 "'tool' must be one of"),
    "negative radius": (lambda f: f["episodes/b"].attrs.__setitem__("tool_radius", -0.1), "b", None,
                        ">= 0"),
    "properties not json": (lambda f: f["episodes/b"].attrs.__setitem__("properties", "{stiff: 1"),
                            "b", None, "'properties' is not valid JSON"),
    "properties nan": (lambda f: f["episodes/b"].attrs.__setitem__("properties", '{"k": NaN}'),
                       "b", None, "must be finite"),
    "properties bool": (lambda f: f["episodes/b"].attrs.__setitem__("properties", '{"k": true}'),
                        "b", None, "must be a number"),
    "effects list": (lambda f: f["episodes/b"].attrs.__setitem__("effects", "[1, 2]"), "b", None,
                     "JSON object"),
    "seed float": (lambda f: f["episodes/b"].attrs.__setitem__("seed", 1.5), "b", None, "'seed'"),
    "wrong format": (lambda f: f.attrs.__setitem__("format", "other"), None, None, "'format'"),
    "version 2": (lambda f: f.attrs.__setitem__("version", 2), None, None, "'version' must be 1"),
    "empty material": (lambda f: f.attrs.__setitem__("material", ""), None, None, "'material'"),
    "no episodes": (lambda f: f.__delitem__("episodes"), None, None, "'/episodes' is missing"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_reader_names_file_episode_push_and_rule(valid_file, case):
    mutate, episode, push, rule = BROKEN[case]
    with h5py.File(valid_file, "r+") as f:
        mutate(f)
    before = valid_file.read_bytes()
    with pytest.raises(EpisodeFormatError) as caught:
        validate_file(valid_file)
    err = caught.value
    assert (err.file, err.episode, err.push) == (str(valid_file), episode, push)
    assert rule in err.rule
    message = str(err)
    assert "\n" not in message and message.startswith(f"{valid_file}: ")
    assert (f"episode '{episode}'" in message) == (episode is not None)
    assert (f"push '{push}'" in message) == (push is not None)
    assert valid_file.read_bytes() == before  # reading changes nothing on disk


@pytest.mark.parametrize("damage", ["truncated", "not hdf5", "missing"])
def test_unreadable_files_raise_format_error(valid_file, damage):
    if damage == "truncated":
        valid_file.write_bytes(valid_file.read_bytes()[: valid_file.stat().st_size // 2])
    elif damage == "not hdf5":
        valid_file.write_text("episode,x,y\n0,1,2\n")
    else:
        valid_file.unlink()
    with pytest.raises(EpisodeFormatError) as caught:
        EpisodeReader(valid_file)
    assert caught.value.rule.startswith("not a readable HDF5 file (")
    assert str(caught.value).startswith(f"{valid_file}: not a readable HDF5 file")
    assert "\n" not in str(caught.value)


def test_damaged_chunk_is_reported_at_its_push(valid_file):
    with h5py.File(valid_file, "r") as f:
        chunk = f["episodes/b/pushes/01/object"].id.get_chunk_info(0)
    data = bytearray(valid_file.read_bytes())
    data[chunk.byte_offset:chunk.byte_offset + chunk.size] = b"\xff" * chunk.size
    valid_file.write_bytes(bytes(data))
    with EpisodeReader(valid_file) as reader:
        assert len(reader.read("a").pushes) == 2
        with pytest.raises(EpisodeFormatError) as caught:
            reader.read("b")
    assert (caught.value.episode, caught.value.push) == ("b", "01")
    assert caught.value.rule.startswith("not a readable HDF5 file")


def test_error_message_is_one_line_without_absent_parts():
    assert str(EpisodeFormatError("f.h5", "bad\nthing", "e", "01")) == \
        "f.h5: episode 'e', push '01': bad thing"
    assert str(EpisodeFormatError("f.h5", "bad", "e")) == "f.h5: episode 'e': bad"
    assert str(EpisodeFormatError("f.h5", "bad")) == "f.h5: bad"


def test_missing_episode_is_a_format_error_and_a_key_error(valid_file):
    with EpisodeReader(valid_file) as reader:
        with pytest.raises(EpisodeFormatError, match="episode 'zz'"):
            reader.read("zz")
        with pytest.raises(KeyError):
            reader.read("zz")


# --- the writer: same rules, atomic ---------------------------------------------------------

def _with_push1(**changes) -> Episode:
    good = make_push(1)
    bad = Push(**{**{k: getattr(good, k) for k in ("object", "tool", "time", "action",
                                                    "correspondence", "grasp")}, **changes})
    return make_episode("e", pushes=(make_push(0), bad))


INVALID = {
    "T=1": (_with_push1(object=np.zeros((1, 4, 3)), tool=np.zeros((1, 2, 3)), time=[0.0]), "01",
            "T >= 2"),
    "nan": (_with_push1(tool=np.full((3, 2, 3), np.nan)), "01", "'tool' holds non-finite"),
    "int positions": (_with_push1(object=np.zeros((3, 4, 3), np.int64)), "01", "dtype int64"),
    "time decreasing": (_with_push1(time=[0.0, 0.2, 0.1]), "01", "strictly increasing"),
    "correspondence 3": (_with_push1(correspondence=3), "01", "'correspondence'"),
    "bad tool": (make_episode("e", tool="hammer"), None, "'tool' must be one of"),
    "properties inf": (make_episode("e", properties={"k": float("inf")}), None, "finite"),
    "properties key": (make_episode("e", effects={1: 0.5}), None, "keys must be str"),
    "extra shadows": (make_episode("e", extra={"tool": "board"}), None, "'extra' key"),
    "no pushes": (make_episode("e", pushes=()), None, "at least one"),
    "seed float": (make_episode("e", seed=1.5), None, "'seed'"),
}


def _listing(directory) -> list[str]:
    return sorted(os.listdir(directory))


@pytest.mark.parametrize("case", sorted(INVALID))
def test_writer_rejects_invalid_episode_and_leaves_disk_untouched(tmp_path, case):
    episode, push, rule = INVALID[case]
    path = tmp_path / "out.h5"
    path.write_bytes(b"previous contents")
    with pytest.raises(EpisodeFormatError) as caught:
        write_episodes(path, "rope", "sim/test", [make_episode("first"), episode])
    err = caught.value
    assert (err.file, err.episode, err.push) == (str(path), "e", push) and rule in err.rule
    assert "\n" not in str(err)
    assert _listing(tmp_path) == ["out.h5"] and path.read_bytes() == b"previous contents"


def test_writer_rejects_duplicate_names_and_leaves_no_file(tmp_path):
    path = tmp_path / "dup.h5"
    with pytest.raises(EpisodeFormatError, match="episode 'a': an episode of this name"):
        write_episodes(path, "rope", "sim/test", [make_episode("a"), make_episode("a")])
    assert _listing(tmp_path) == []


def test_writer_rejects_bad_root_attrs(tmp_path):
    with pytest.raises(EpisodeFormatError, match="'material'"):
        EpisodeWriter(tmp_path / "x.h5", "", "sim/test")


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_exception_in_block_discards_temp_file(tmp_path, error):
    path = tmp_path / "out.h5"
    path.write_bytes(b"previous contents")
    with pytest.raises(error):
        with EpisodeWriter(path, "rope", "sim/test") as writer:
            writer.write(make_episode("a"))
            # While writing, only the temporary file changes; the target is untouched.
            assert f".out.h5.tmp-{os.getpid()}" in _listing(tmp_path)
            assert path.read_bytes() == b"previous contents"
            raise error("stop")
    assert _listing(tmp_path) == ["out.h5"] and path.read_bytes() == b"previous contents"


def test_caught_format_error_writes_nothing_of_that_episode(tmp_path):
    path = tmp_path / "out.h5"
    with EpisodeWriter(path, "rope", "sim/test") as writer:
        writer.write(make_episode("good"))
        with pytest.raises(EpisodeFormatError):
            writer.write(make_episode("bad", tool="hammer"))
        writer.write(make_episode("later", pushes=1))
    assert _listing(tmp_path) == ["out.h5"]
    with EpisodeReader(path) as reader:
        assert sorted(reader.names) == ["good", "later"]


# --- streaming ------------------------------------------------------------------------------

def test_reader_reads_datasets_only_for_the_episode_asked(valid_file, monkeypatch):
    reads = []
    original = h5py.Dataset.__getitem__

    def counting(self, key):
        reads.append(self.name)
        return original(self, key)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", counting)
    with EpisodeReader(valid_file) as reader:
        assert len(reader) == 2 and reader.names == ["a", "b"]
        assert reads == []  # opening and listing touch no dataset
        episodes = iter(reader)
        assert next(episodes).name == "a"
        assert reads and all(name.startswith("/episodes/a/") for name in reads)


def test_reader_yields_good_episodes_before_a_broken_one(valid_file):
    with h5py.File(valid_file, "r+") as f:
        replace(f["episodes/b/pushes/00"], "object", np.zeros((3, 4, 3), np.int16))
    with EpisodeReader(valid_file) as reader:
        episodes = iter(reader)
        first = next(episodes)
        assert first.name == "a" and len(first.pushes) == 2
        with pytest.raises(EpisodeFormatError, match="episode 'b', push '00'"):
            next(episodes)
        assert reader.read("a").tool == "stick"
