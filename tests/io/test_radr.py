"""Rad-R training_cache.h5 reader."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.io.radr import CACHE_RATE_HZ, RadRCache, write_radr_cache
from scorelm.radar import CascadeGeometry, ChirpProfile
from scorelm.recordings import Fault, FrameSource

P = ChirpProfile(n_samples=16, n_loops=4, adc_start_s=1e-6)
G = CascadeGeometry.single_chip(3)


def make_cache(path, captures=("yaw0", "degrade1", "vib1", "healthy"), per=3, seed=0, **kw):
    rng = np.random.default_rng(seed)
    shape = G.frame_shape(P)
    caps, idx = [], []
    for c in captures:
        caps += [c] * per
        idx += list(rng.permutation(np.arange(per) * 3 + 7))   # shuffled frame numbers
    n = len(caps)
    iq = (rng.normal(size=(n, *shape)) + 1j * rng.normal(size=(n, *shape))).astype(np.complex64)
    rd = rng.random((n, 8, 8)).astype(np.float32)
    write_radr_cache(path, iq, caps, idx, rd_map=rd, **kw)
    return iq, caps, np.asarray(idx)


def test_alias_capture_names_map_to_canonical_recordings_with_labels(tmp_path):
    iq, caps, idx = make_cache(tmp_path / "training_cache.h5")
    cache = RadRCache(tmp_path / "training_cache.h5", profile=P, geometry=G)
    assert isinstance(cache, FrameSource)
    assert cache.recordings() == ["healthy", "vibration1", "misalignment1", "degradation2"]
    info = cache.frame_infos("yaw0")
    assert [(i.fault, i.severity) for i in info] == [(int(Fault.MISALIGNMENT), 1)] * 3
    assert cache.frame_infos("degradation2")[0].fault == int(Fault.DEGRADATION)
    assert cache.frame_infos("degradation2")[0].severity == 2


def test_frames_are_sorted_by_frame_idx_and_read_back_exactly(tmp_path):
    iq, caps, idx = make_cache(tmp_path / "c.h5")
    cache = RadRCache(tmp_path / "c.h5", profile=P, geometry=G)
    rows = [i for i, c in enumerate(caps) if c == "vib1"]
    rows = sorted(rows, key=lambda r: idx[r])
    assert cache.source_frame_index("vibration1").tolist() == sorted(idx[rows].tolist())
    for pos, r in enumerate(rows):
        np.testing.assert_array_equal(cache.read("vibration1", pos), iq[r])
    np.testing.assert_array_equal(cache.rd_map("vib1", 0).shape, (8, 8))
    times = [i.time_s for i in cache.frame_infos("vibration1")]
    np.testing.assert_allclose(times, np.arange(3) / CACHE_RATE_HZ)
    assert [i.index for i in cache.frame_infos("vibration1")] == [0, 1, 2]


def test_iq_stored_with_trailing_real_imag_axis_reads_as_complex(tmp_path):
    iq, caps, idx = make_cache(tmp_path / "c.h5", captures=("healthy",), split_complex=True)
    cache = RadRCache(tmp_path / "c.h5", profile=P, geometry=G)
    order = np.argsort(idx, kind="stable")
    got = cache.read("healthy", 1)
    assert got.dtype == np.complex64
    np.testing.assert_allclose(got, iq[order[1]], rtol=1e-6)


def test_missing_iq_key_lists_the_files_keys(tmp_path):
    make_cache(tmp_path / "c.h5", iq_key="cube_data")
    with pytest.raises(DataError) as err:
        RadRCache(tmp_path / "c.h5", profile=P, geometry=G)
    msg = str(err.value)
    assert "c.h5" in msg and "'iq'" in msg and "cube_data" in msg and "frame_idx" in msg and "rd_map" in msg
    cache = RadRCache(tmp_path / "c.h5", key_map={"iq": "cube_data"}, profile=P, geometry=G)
    assert cache.keys["iq"] == "cube_data"


def test_explicitly_named_optional_key_must_exist(tmp_path):
    make_cache(tmp_path / "c.h5")
    with pytest.raises(DataError, match="severity.*sev_code"):
        RadRCache(tmp_path / "c.h5", key_map={"severity": "sev_code"}, profile=P, geometry=G)


def test_nan_frame_is_reported_with_file_dataset_and_frame(tmp_path):
    make_cache(tmp_path / "c.h5", captures=("healthy",))
    with h5py.File(tmp_path / "c.h5", "a") as f:
        row = int(np.argsort(f["frame_idx"][()])[2])
        a = f["iq"][row]
        a[0, 0, 0] = np.nan
        f["iq"][row] = a
    cache = RadRCache(tmp_path / "c.h5", profile=P, geometry=G)
    cache.read("healthy", 0)
    with pytest.raises(DataError, match=rf"c.h5: dataset 'iq' frame {row} \(capture 'healthy'"):
        cache.read("healthy", 2)


def test_wrong_frame_shape_is_rejected(tmp_path):
    make_cache(tmp_path / "c.h5")
    with pytest.raises(DataError, match=r"c.h5.*must be complex \(N, 4, 16, 192\)"):
        RadRCache(tmp_path / "c.h5", profile=P)


def test_file_labels_disagreeing_with_the_table_are_rejected(tmp_path):
    make_cache(tmp_path / "ok.h5", captures=("vib2", "block1"), per=2,
               fault=["vibration"] * 2 + ["blockage"] * 2, severity=[2, 2, 1, 1])
    cache = RadRCache(tmp_path / "ok.h5", profile=P, geometry=G)
    assert cache.file_labels["vibration2"] == (int(Fault.VIBRATION), 2)
    make_cache(tmp_path / "bad.h5", captures=("vib2", "block1"), per=2, fault=["blockage"] * 4)
    with pytest.raises(DataError, match="bad.h5.*'vibration2' is labelled blockage"):
        RadRCache(tmp_path / "bad.h5", profile=P, geometry=G)


def test_unknown_capture_takes_the_files_labels(tmp_path):
    make_cache(tmp_path / "c.h5", captures=("parking_lot",), per=2, fault=[3, 3], severity=[1, 1])
    cache = RadRCache(tmp_path / "c.h5", profile=P, geometry=G)
    assert cache.recordings() == ["parking_lot"]
    assert (cache.frame_infos("parking_lot")[0].fault, cache.frame_infos("parking_lot")[0].severity) == (3, 1)


def test_identity_follows_the_cache_content_and_survives_a_move(tmp_path):
    make_cache(tmp_path / "a.h5")
    ident = RadRCache(tmp_path / "a.h5", profile=P, geometry=G).identity()
    (tmp_path / "a.h5").rename(tmp_path / "b.h5")
    assert RadRCache(tmp_path / "b.h5", profile=P, geometry=G).identity() == ident and ident.startswith("radr:")
    make_cache(tmp_path / "c.h5", seed=1)
    assert RadRCache(tmp_path / "c.h5", profile=P, geometry=G).identity() != ident
