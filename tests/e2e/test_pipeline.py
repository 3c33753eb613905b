import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.io.stores import load_frameset, token_store_path
from scorelm.pipeline import extract_tokens, load_campaign, open_frames, open_source, source_identity
from scorelm.recordings import Fault



def test_extract_writes_one_complete_store_per_recording(ci_tokens, ci_subset):
    frames = load_frameset(ci_tokens)
    assert frames.recordings() == ci_subset
    assert frames.tokens.shape[1:] == (16, 566) and frames.rd_maps.shape[1:] == (4, 64, 120)
    assert set(np.unique(frames.labels)) == {int(f) for f in Fault}
    # the simulated all-zero-device run is flagged by the front end's quality check
    b2 = frames.of_recording("blockage2")
    assert (~frames.quality[b2]).sum() == 3 and frames.quality[frames.of_recording("healthy")].all()


def test_each_token_store_records_the_numerics_of_the_machine_that_extracted_it(ci_tokens):
    import json

    import h5py

    from scorelm.numerics import numerics

    with h5py.File(token_store_path(ci_tokens, "healthy"), "r") as f:
        meta = json.loads(f.attrs["meta_json"])
    assert json.loads(meta["numerics"]) == numerics()


def test_extract_resumes_by_skipping_complete_stores(ci_campaign, ci_tokens):
    path = token_store_path(ci_tokens, "healthy")
    before = path.stat().st_mtime_ns
    calls = []
    extract_tokens(load_campaign(ci_campaign), ci_tokens, recordings=["healthy"],
                   progress=lambda rec, done, total: calls.append((done, total)))
    assert path.stat().st_mtime_ns == before
    assert calls == [(24, 24)]


def test_interrupted_extraction_leaves_no_store(ci_campaign, tmp_path):
    camp = load_campaign(ci_campaign)

    def stop(rec, done, total):
        if done == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        extract_tokens(camp, tmp_path, recordings=["vibration1"], progress=stop)
    assert not any(tmp_path.glob("*.h5"))


def test_open_source_names_the_path_it_cannot_read(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        open_source(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="unrecognised input"):
        open_source(tmp_path / "empty")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an HDF5 file" * 8)
    with pytest.raises(DataError, match="junk.h5.*cannot open as HDF5.*IQ store or a Rad-R"):
        open_source(junk)
    (tmp_path / "h5dir").mkdir()
    (tmp_path / "h5dir" / "rec.h5").write_bytes(b"not an HDF5 file" * 8)
    with pytest.raises(DataError, match="h5dir.*expected IQ stores.*found none"):
        open_source(tmp_path / "h5dir")


def test_open_source_reads_a_rad_r_cache_under_given_dataset_names_and_refuses_them_elsewhere(ci_campaign, tmp_path):
    from scorelm.io.radr import RadRCache, write_radr_cache
    from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE

    iq = np.zeros((1, *DEFAULT_GEOMETRY.frame_shape(DEFAULT_PROFILE)), np.complex64)
    write_radr_cache(tmp_path / "training_cache.h5", iq, ["vib1"], [3], iq_key="cube_data")
    with pytest.raises(DataError, match="no dataset for 'iq'.*--radr-key iq=<name>"):
        open_source(tmp_path / "training_cache.h5")
    cache = open_source(tmp_path / "training_cache.h5", radr_keys={"iq": "cube_data"})
    assert isinstance(cache, RadRCache) and cache.recordings() == ["vibration1"]
    with pytest.raises(DataError, match="Rad-R cache only.*this input is a folder"):
        open_source(ci_campaign, radr_keys={"iq": "cube_data"})
    (tmp_path / "capture").mkdir()
    (tmp_path / "capture" / "slave1_0000_data.bin").write_bytes(b"\0" * 7)     # a damaged TI capture
    with pytest.raises(DataError, match="Rad-R cache only.*this input is a folder"):   # named before it is read
        open_source(tmp_path / "capture", radr_keys={"iq": "cube_data"})
    from scorelm.io.stores import write_iq_store

    store = write_iq_store(tmp_path / "vibration1.iq.h5", cache, "vibration1")   # one file, not a Rad-R cache
    with pytest.raises(DataError, match="Rad-R cache only.*read as IQStore"):
        open_source(store, radr_keys={"iq": "cube_data"})


def test_in_memory_front_end_matches_the_token_store(ci_campaign, ci_tokens):
    mem = open_frames(ci_campaign, recordings=["vibration2"])
    stored = load_frameset(ci_tokens, recordings=["vibration2"])
    np.testing.assert_allclose(mem.tokens, stored.tokens, rtol=0, atol=0)
    assert np.array_equal(mem.quality, stored.quality)


def test_one_read_per_frame_gives_the_same_tokens_and_antenna_levels_as_two_passes(ci_campaign):
    from scorelm.pipeline import antenna_levels_of, frames_from_source

    src = load_campaign(ci_campaign)
    reads = []
    orig = src.read
    src.read = lambda rec, p: reads.append((rec, p)) or orig(rec, p)
    frames = frames_from_source(src, recordings=["degradation1"])
    n = len(src.frame_infos("degradation1"))
    assert sorted(reads) == [("degradation1", p) for p in range(n)]              # each frame read once
    ref, _ = antenna_levels_of(load_campaign(ci_campaign), "degradation1", 16)
    np.testing.assert_allclose(frames.antenna_levels, ref, rtol=0, atol=1e-9)
    assert frames.meta["antenna_levels"]["n_bins"] == 16 and frames.meta["antenna_levels"]["n_rx"] == 16


def test_token_stores_carry_the_antenna_levels_and_stores_without_them_read_as_none(ci_campaign, ci_tokens, tmp_path):
    import shutil

    import h5py

    mem = open_frames(ci_campaign, recordings=["blockage2"])
    stored = load_frameset(ci_tokens, recordings=["blockage2"])
    np.testing.assert_allclose(stored.antenna_levels, mem.antenna_levels, rtol=0, atol=1e-9)
    assert stored.meta["antenna_levels"] == mem.meta["antenna_levels"]
    both = load_frameset(ci_tokens, recordings=["healthy", "blockage2"])
    assert both.antenna_levels.shape == (len(both), 28)
    old = tmp_path / "old"
    old.mkdir()
    for name in ("healthy", "blockage2"):
        shutil.copy(ci_tokens / f"{name}.tokens.h5", old)
    with h5py.File(old / "blockage2.tokens.h5", "a") as f:      # as written before the stores held levels
        del f["antenna_levels"]
        del f.attrs["antenna_levels_json"]
    mixed = load_frameset(old)
    assert mixed.antenna_levels is None and "antenna_levels" not in mixed.meta
    with h5py.File(old / "healthy.tokens.h5", "a") as f:        # levels of another definition
        f.attrs["antenna_levels_json"] = '{"n_bins": 16, "n_rx": 16, "range_window": "hann", "levels_version": 2}'
    stale = load_frameset(old, recordings=["healthy"])
    assert stale.antenna_levels is None and stale.meta["antenna_levels_stale"]["levels_version"] == 2


def test_a_frame_source_without_a_content_identity_is_refused_before_any_store_is_written(ci_campaign, tmp_path):
    camp = load_campaign(ci_campaign)

    class Anonymous:                       # reads the same frames, but cannot say what it reads
        geometry = camp.geometry

        def recordings(self):
            return ["healthy"]

        def frame_infos(self, rec):
            return camp.frame_infos(rec)

        def read(self, rec, i):
            return camp.read(rec, i)
    assert source_identity(camp) == camp.identity()
    with pytest.raises(TypeError, match="Anonymous has no content identity"):
        extract_tokens(Anonymous(), tmp_path)
    assert not any(tmp_path.iterdir())


def test_a_pass_in_this_process_keeps_nothing_of_an_earlier_source(ci_campaign):
    from scorelm.pipeline import frames_from_source
    from scorelm.protocol.antennas import _Head

    camp = load_campaign(ci_campaign)
    head = frames_from_source(_Head(camp, 8), recordings=["healthy"])       # the first 8 frames only
    full = frames_from_source(camp, recordings=["healthy"])                 # then all of the same recording
    assert len(head.tokens) == 8 and len(full.tokens) == len(camp.frame_infos("healthy"))
    np.testing.assert_array_equal(full.tokens[:8], head.tokens)
