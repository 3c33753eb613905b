"""IQ stores and token stores: round trips, atomicity, resumability, FrameSet assembly."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.io.stores import (IQStore, IQStoreWriter, TokenStoreWriter, iq_store_path, is_complete,
                               load_frameset, read_token_store, token_store_path, write_iq_store)
from scorelm.radar import CascadeGeometry, ChirpProfile, TokenLayout
from scorelm.recordings import FrameInfo, FrameSource, recording_spec

P = ChirpProfile(n_samples=16, n_loops=4, adc_start_s=1e-6)
G = CascadeGeometry.single_chip(3)
SHAPE = G.frame_shape(P)
LAYOUT = TokenLayout.for_radar(P, G, max_peaks=4)
RD = (G.n_devices, P.n_loops, 6)


def info(rec, i, ok=True):
    try:
        spec = recording_spec(rec)
        f, s = int(spec.fault), spec.severity
    except KeyError:
        f, s = -1, -1
    return FrameInfo(rec, i, 0.3 * i, float("nan") if i % 2 else 1.0, f, s, ok)


def frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, *SHAPE)) + 1j * rng.normal(size=(n, *SHAPE))).astype(np.complex64)


def write_iq(folder, rec, n=3, seed=0):
    fr = frames(n, seed)
    with IQStoreWriter(iq_store_path(folder, rec), rec, n, SHAPE,
                       {"profile": P, "geometry": G, "source": f"sim:{rec}"}) as w:
        for i in reversed(range(n)):                      # any write order
            w.write(i, fr[i], info(rec, i))
    return fr


def token_payload(n, seed=0):
    rng = np.random.default_rng(seed)
    tokens = rng.normal(size=(n, LAYOUT.max_peaks, LAYOUT.token_width)).astype(np.float32)
    mask = rng.random((n, LAYOUT.max_peaks)) > 0.3
    peaks = rng.integers(-1, 50, size=(n, LAYOUT.max_peaks, 2)).astype(np.int16)
    rd = rng.normal(size=(n, *RD)).astype(np.float32)
    return tokens, mask, peaks, rd


def write_tokens(folder, rec, n=3, seed=0, meta=None, quality=None):
    t, m, p, r = token_payload(n, seed)
    meta = {"frontend": {"min_range_bin": 8}, "geometry": G, "profile": P} if meta is None else meta
    with TokenStoreWriter(token_store_path(folder, rec), rec, n, LAYOUT, *RD, meta=meta) as w:
        for i in range(n):
            w.write(i, t[i], m[i], p[i], r[i], info(rec, i, True if quality is None else quality[i]))
    return t, m, p, r


def test_an_iq_store_folder_without_any_iq_store_is_refused_by_name(tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as f:          # HDF5, but not an IQ store
        f.attrs["kind"] = "something else"
    with pytest.raises(DataError, match=f"{tmp_path.name}.*expected IQ stores.*found none"):
        IQStore(tmp_path)


def test_iq_store_round_trips_frames_infos_and_attributes(tmp_path):
    fr = write_iq(tmp_path, "healthy")
    store = IQStore(tmp_path)
    assert isinstance(store, FrameSource) and store.recordings() == ["healthy"]
    for i in range(3):
        np.testing.assert_array_equal(store.read("healthy", i), fr[i])
    assert store.frame_infos("normal")[0] == info("healthy", 0)          # alias lookup; speed 1.0
    assert np.isnan(store.frame_infos("healthy")[1].ego_speed_m_s)         # NaN speed survives
    got = store.frame_infos("healthy")
    assert [(g.index, g.time_s, g.fault, g.quality_ok) for g in got] == [(i, 0.3 * i, 0, True) for i in range(3)]
    attrs = store.attrs["healthy"]
    assert attrs["complete"] and attrs["source"] == "sim:healthy" and '"n_loops": 4' in attrs["profile_json"]
    with h5py.File(store.path("healthy")) as f:
        assert f["iq"].chunks == (1, *SHAPE) and f["iq"].dtype == np.complex64
    store.close()


def test_write_iq_store_streams_from_a_frame_source(tmp_path):
    fr = write_iq(tmp_path / "a", "vibration1", n=2)
    src = IQStore(tmp_path / "a")
    write_iq_store(tmp_path / "b" / "v.iq.h5", src, "vib1", {"source": "copy"})
    np.testing.assert_array_equal(IQStore(tmp_path / "b").read("vibration1", 1), fr[1])


@pytest.mark.parametrize("bad, match", [(np.zeros((4, 16, 6), np.complex64), r"shape \(4, 16, 12\)"),
                                        (np.full(SHAPE, np.nan, np.complex64), "NaN/Inf")])
def test_iq_writer_rejects_bad_frames_and_leaves_no_file(tmp_path, bad, match):
    target = tmp_path / "x.iq.h5"
    with pytest.raises(DataError, match=match) as err:
        with IQStoreWriter(target, "healthy", 1, SHAPE) as w:
            w.write(0, bad, info("healthy", 0))
    assert "x.iq.h5" in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_writer_leaves_nothing_at_the_final_path(tmp_path):
    target = token_store_path(tmp_path, "blockage1")
    t, m, p, r = token_payload(2)
    with pytest.raises(KeyboardInterrupt):
        with TokenStoreWriter(target, "blockage1", 2, LAYOUT, *RD, meta={}) as w:
            w.write(0, t[0], m[0], p[0], r[0], info("blockage1", 0))
            raise KeyboardInterrupt
    assert not target.exists() and list(tmp_path.iterdir()) == []
    assert not is_complete(target)


def test_token_writer_requires_every_position(tmp_path):
    target = token_store_path(tmp_path, "blockage1")
    t, m, p, r = token_payload(3)
    with pytest.raises(DataError, match=r"all 3 frames; 1 never written \(first: \[1\]\)"):
        with TokenStoreWriter(target, "blockage1", 3, LAYOUT, *RD, meta={}) as w:
            for i in (0, 2):
                w.write(i, t[i], m[i], p[i], r[i], info("blockage1", i))
    assert list(tmp_path.iterdir()) == []


def test_token_writer_validates_shapes_against_layout(tmp_path):
    t, m, p, r = token_payload(1)
    with TokenStoreWriter(tmp_path / "a.tokens.h5", "healthy", 1, LAYOUT, *RD, meta={}) as w:
        with pytest.raises(DataError, match=rf"`tokens` of frame 0 must have shape \(4, {LAYOUT.token_width}\)"):
            w.write(0, t[0][:, :-1], m[0], p[0], r[0], info("healthy", 0))
        with pytest.raises(DataError, match=r"`rd_maps` of frame 0 must have shape \(1, 4, 6\)"):
            w.write(0, t[0], m[0], p[0], r[0][:, :, :5], info("healthy", 0))
        with pytest.raises(DataError, match="belongs to recording 'vibration1'"):
            w.write(0, t[0], m[0], p[0], r[0], info("vibration1", 0))
        w.write(0, t[0], m[0], p[0], r[0], info("healthy", 0))
    assert is_complete(tmp_path / "a.tokens.h5")


def test_a_token_store_with_antenna_levels_needs_finite_levels_of_its_width_on_every_frame(tmp_path):
    from scorelm.dsp.antennas import levels_definition

    t, m, p, r = token_payload(2)
    definition = levels_definition(16, 3)
    with TokenStoreWriter(tmp_path / "a.tokens.h5", "healthy", 2, LAYOUT, *RD, meta={}, levels=(5, definition)) as w:
        with pytest.raises(DataError, match="frame 0: this store needs antenna levels"):
            w.write(0, t[0], m[0], p[0], r[0], info("healthy", 0))
        with pytest.raises(DataError, match=r"`antenna levels` of frame 0 must have shape \(5,\)"):
            w.write(0, t[0], m[0], p[0], r[0], info("healthy", 0), levels=np.zeros(4))
        with pytest.raises(DataError, match="`antenna levels` of frame 1 holds 1 NaN"):
            w.write(1, t[1], m[1], p[1], r[1], info("healthy", 1), levels=np.array([1, 2, np.nan, 4, 5.0]))
        for i in range(2):
            w.write(i, t[i], m[i], p[i], r[i], info("healthy", i), levels=np.arange(5.0) + i)
    fs = read_token_store(tmp_path / "a.tokens.h5")
    assert fs.antenna_levels.tolist() == [[0, 1, 2, 3, 4], [1, 2, 3, 4, 5]] and fs.meta["antenna_levels"] == definition
    import h5py

    with h5py.File(tmp_path / "a.tokens.h5", "a") as f:       # damaged after writing
        f["antenna_levels"][1, 2] = np.nan
    with pytest.raises(DataError, match=r"a\.tokens\.h5.*'antenna_levels' holds 1 NaN"):
        read_token_store(tmp_path / "a.tokens.h5")
    with TokenStoreWriter(tmp_path / "b.tokens.h5", "healthy", 1, LAYOUT, *RD, meta={}) as w:
        with pytest.raises(DataError, match="this store has no antenna levels"):
            w.write(0, t[0], m[0], p[0], r[0], info("healthy", 0), levels=np.zeros(5))
        w.write(0, t[0], m[0], p[0], r[0], info("healthy", 0))
    assert read_token_store(tmp_path / "b.tokens.h5").antenna_levels is None


def test_token_store_round_trips_into_a_frameset(tmp_path):
    t, m, p, r = write_tokens(tmp_path, "blockage2", n=4, quality=[True, False, False, True])
    fs = read_token_store(token_store_path(tmp_path, "blockage2"))
    np.testing.assert_array_equal(fs.tokens, t)
    np.testing.assert_array_equal(fs.mask, m)
    np.testing.assert_array_equal(fs.peaks, p)
    np.testing.assert_array_equal(fs.rd_maps, r)
    assert fs.quality.tolist() == [True, False, False, True]
    assert fs.labels.tolist() == [3] * 4 and fs.severity.tolist() == [2] * 4
    assert fs.recording.tolist() == ["blockage2"] * 4 and fs.index.tolist() == [0, 1, 2, 3]
    assert fs.meta["layout"]["max_peaks"] == 4 and fs.meta["frontend"] == {"min_range_bin": 8}


def test_is_complete_checks_the_config_hash(tmp_path):
    write_tokens(tmp_path, "healthy", meta={"config_hash": "abc123"})
    path = token_store_path(tmp_path, "healthy")
    assert is_complete(path) and is_complete(path, "abc123") and not is_complete(path, "other")
    assert not is_complete(tmp_path / "absent.tokens.h5")


def test_incomplete_or_foreign_file_is_rejected_by_the_reader(tmp_path):
    write_tokens(tmp_path, "healthy")
    path = token_store_path(tmp_path, "healthy")
    with h5py.File(path, "a") as f:
        f.attrs["complete"] = False
    with pytest.raises(DataError, match="healthy.tokens.h5: store is incomplete"):
        read_token_store(path)
    with h5py.File(path, "a") as f:
        f.attrs["complete"] = True
        del f["mask"]
    with pytest.raises(DataError, match=r"lacks datasets \['mask'\]"):
        read_token_store(path)


def test_default_config_hash_follows_the_configuration(tmp_path):
    write_tokens(tmp_path / "a", "healthy", meta={"frontend": {"threshold_db": 12}})
    write_tokens(tmp_path / "b", "healthy", meta={"frontend": {"threshold_db": 12}})
    write_tokens(tmp_path / "c", "healthy", meta={"frontend": {"threshold_db": 10}})
    h = [read_token_store(token_store_path(tmp_path / x, "healthy")).meta["config_hash"] for x in "abc"]
    assert h[0] == h[1] != h[2]


def test_load_frameset_orders_recordings_and_reads_iq(tmp_path):
    tok, iq = tmp_path / "tokens", tmp_path / "iq"
    names = ["zeta_lot", "vibration1", "alpha_lot", "healthy"]
    raw = {}
    for k, rec in enumerate(names):
        write_tokens(tok, rec, n=2, seed=k)
        raw[rec] = write_iq(iq, rec, n=2, seed=k)
    fs = load_frameset(tok, iq_source=IQStore(iq))
    assert fs.recordings() == ["healthy", "vibration1", "alpha_lot", "zeta_lot"]
    assert len(fs) == 8 and fs.labels.tolist() == [0, 0, 1, 1, -1, -1, -1, -1]
    np.testing.assert_array_equal(fs.iq(3), raw["vibration1"][1])
    sub = load_frameset(tok, recordings=["vib1", "healthy"])
    assert sub.recordings() == ["healthy", "vibration1"] and sub.iq_reader is None
    with pytest.raises(DataError, match="no token store for recording 'blockage1'"):
        load_frameset(tok, recordings=["blockage1"])


def test_load_frameset_refuses_mixed_configurations(tmp_path):
    write_tokens(tmp_path, "healthy", meta={"config_hash": "one"})
    write_tokens(tmp_path, "vibration2", meta={"config_hash": "two"})
    with pytest.raises(DataError, match="vibration2.tokens.h5: config_hash must match"):
        load_frameset(tmp_path)


def test_empty_token_folder_is_an_error(tmp_path):
    with pytest.raises(DataError, match="found none"):
        load_frameset(tmp_path)


def test_identity_is_the_written_source_or_else_the_files_content(tmp_path):
    write_iq(tmp_path / "one", "healthy")
    assert IQStore(tmp_path / "one").identity() == "sim:healthy"                  # the source it was written from
    write_iq(tmp_path / "two", "healthy")
    write_iq(tmp_path / "two", "vibration1", seed=1)                             # sources disagree: content
    ident = IQStore(tmp_path / "two").identity()
    assert ident.startswith("iq-store:")
    write_iq(tmp_path / "three", "healthy")
    write_iq(tmp_path / "three", "vibration1", seed=2)
    assert IQStore(tmp_path / "three").identity() != ident
