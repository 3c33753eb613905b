"""TI MMWCAS raw capture reader and writer."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.io import cascade
from scorelm.io.cascade import (ENTRY_BYTES, ENTRY_FORMAT, HEADER_BYTES, HEADER_FORMAT, HEADER_TAG, ENTRY_TAG,
                                CascadeCapture, device_frame_bytes, read_index, write_cascade_capture)
from scorelm.radar import CascadeGeometry, ChirpProfile
from scorelm.recordings import Fault, FrameSource

SMALL = ChirpProfile(n_samples=16, n_loops=4, adc_start_s=1e-6)
MMWCAS = CascadeGeometry.mmwcas()
CHIP = CascadeGeometry.single_chip(3)


def random_frames(n, profile, geometry, seed=0, scale=300.0):
    rng = np.random.default_rng(seed)
    shape = geometry.frame_shape(profile)
    return [(rng.normal(size=shape) * scale + 1j * rng.normal(size=shape) * scale) for _ in range(n)]


def quantised(frame):
    q = lambda x: np.clip(np.rint(x), -32768, 32767)
    return (q(frame.real) + 1j * q(frame.imag)).astype(np.complex64)


def test_round_trip_equals_int16_quantised_input(tmp_path):
    frames = random_frames(3, SMALL, MMWCAS)
    frames[1][0, 0, 0] = 1e6 - 1e6j      # clipped to the int16 range
    frames[1][0, 1, 0] = 2.5 + 0.5j      # rounds half to even
    write_cascade_capture(tmp_path, frames, SMALL, MMWCAS)
    cap = CascadeCapture(tmp_path, SMALL, MMWCAS, skip_first_frame=False)
    assert len(cap) == 3
    for i, f in enumerate(frames):
        got = cap.read(cap.recording, i)
        assert got.dtype == np.complex64 and got.shape == (4, 16, 192)
        np.testing.assert_array_equal(got, quantised(f))
    assert cap.read(None, 1)[0, 0, 0] == 32767 - 32768j


def test_single_chip_geometry_round_trips_through_same_code(tmp_path):
    frames = random_frames(2, SMALL, CHIP, seed=3)
    write_cascade_capture(tmp_path, frames, SMALL, CHIP)
    assert (tmp_path / "chip_0000_data.bin").stat().st_size == 2 * device_frame_bytes(SMALL, CHIP)
    cap = CascadeCapture(tmp_path, SMALL, CHIP, skip_first_frame=False)
    assert cap.frame_shape == (4, 16, 12)
    np.testing.assert_array_equal(cap.read(None, 1), quantised(frames[1]))


def test_full_size_mmwcas_round_trip_with_first_frame_skipped(tmp_path):
    profile = ChirpProfile()
    frames = random_frames(3, profile, MMWCAS, seed=1)
    write_cascade_capture(tmp_path, iter(frames), profile, MMWCAS)
    assert (tmp_path / "slave3_0000_data.bin").stat().st_size == 3 * 3_145_728
    cap = CascadeCapture(tmp_path)
    assert len(cap) == 2 and cap.frame_shape == (64, 256, 192)
    for pos, (frame, info) in enumerate(cap):
        np.testing.assert_array_equal(frame, quantised(frames[pos + 1]))
        assert info.index == pos


def _write_raw_segment(folder: Path, device_arrays, timestamps, segment=0):
    """Write device files by hand, without the package writer: arrays int16 (L, T, S, R, 2)."""
    for d, (name, arr) in enumerate(device_arrays.items()):
        n_frames = arr.shape[0]
        fb = arr[0].nbytes
        (folder / f"{name}_{segment:04d}_data.bin").write_bytes(arr.astype("<i2").tobytes())
        L, T, S, R, _ = arr.shape[1:]
        head = struct.pack("<IIIIQ", HEADER_TAG, 1, 0, n_frames, arr.nbytes)
        entries = b"".join(struct.pack("<HHIHH4IIQQ", ENTRY_TAG, 1, d << 8, S * R * 2, T * L, 0, 0, 0, 0,
                                       fb, timestamps[k], k * fb) for k in range(n_frames))
        (folder / f"{name}_{segment:04d}_idx.bin").write_bytes(head + entries)


def test_value_encoding_slot_and_rx_lands_at_channel_slot_times_16_plus_rx(tmp_path):
    p, g = SMALL, MMWCAS
    L, T, S, R = p.n_loops, g.n_tx, p.n_samples, g.rx_per_device
    arrays = {}
    for d, name in enumerate(g.device_names):
        a = np.zeros((1, L, T, S, R, 2), np.int16)
        slot = np.arange(T)[None, :, None, None]
        rx = d * R + np.arange(R)[None, None, None, :]
        a[0, ..., 0] = slot * 100 + rx                                   # I encodes (slot, global rx)
        a[0, ..., 1] = np.arange(L)[:, None, None, None] * 10 + np.arange(S)[None, None, :, None] % 10  # Q: loop, sample
        arrays[name] = a
    _write_raw_segment(tmp_path, arrays, [1000])
    frame = CascadeCapture(tmp_path, p, g, skip_first_frame=False).read(None, 0)
    c = np.arange(g.n_channels)
    np.testing.assert_array_equal(frame.real[2, 5], (c // 16) * 100 + c % 16)
    np.testing.assert_array_equal(frame.imag[:, 7, 33], np.arange(L) * 10 + 7)
    # device d owns channels whose rx lies in d*4 .. d*4+3
    for d in range(g.n_devices):
        rx = frame.real[0, 0, g.device_channels(d)].astype(int) % 100
        assert set(rx) == set(range(d * R, (d + 1) * R))


def test_tx_order_is_read_from_mmwave_json(tmp_path):
    order = (1, 4, 7, 10, 2, 5, 8, 11, 3, 6, 9, 12)
    write_cascade_capture(tmp_path, random_frames(1, SMALL, MMWCAS), SMALL, MMWCAS.with_tx_order(order))
    cap = CascadeCapture(tmp_path, SMALL, MMWCAS, skip_first_frame=False)
    assert cap.tx_order_source == "json" and cap.geometry.tx_order == order
    doc = json.loads((tmp_path / "capture.mmwave.json").read_text())
    # slot 0 fires TX 1 = master's bit 0; slot 1 fires TX 4 = slave1's bit 0
    assert doc["mmWaveDevices"][0]["rfConfig"]["rlChirps"][0]["rlChirpCfg_t"]["txEnable"] == "0x1"
    assert doc["mmWaveDevices"][1]["rfConfig"]["rlChirps"][1]["rlChirpCfg_t"]["txEnable"] == "0x1"


def test_tx_order_falls_back_to_geometry_without_json(tmp_path):
    write_cascade_capture(tmp_path, random_frames(1, SMALL, MMWCAS), SMALL, MMWCAS, write_json=False)
    cap = CascadeCapture(tmp_path, SMALL, MMWCAS.with_tx_order(tuple(range(1, 13))), skip_first_frame=False)
    assert cap.tx_order_source == "geometry" and cap.geometry.tx_order == tuple(range(1, 13))


def test_json_firing_two_tx_in_one_slot_is_rejected(tmp_path):
    write_cascade_capture(tmp_path, random_frames(1, SMALL, MMWCAS), SMALL, MMWCAS)
    path = tmp_path / "capture.mmwave.json"
    doc = json.loads(path.read_text())
    doc["mmWaveDevices"][0]["rfConfig"]["rlChirps"][0]["rlChirpCfg_t"]["txEnable"] = "0x1"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match="capture.mmwave.json.*exactly one TX"):
        CascadeCapture(tmp_path, SMALL, MMWCAS)


def test_first_frame_of_each_segment_is_skipped_by_default(tmp_path):
    frames = random_frames(6, SMALL, CHIP, seed=2)
    stamps = [10_000_000 + 100_000 * i for i in range(6)]
    write_cascade_capture(tmp_path, frames[:3], SMALL, CHIP, timestamps_us=stamps[:3], segment=0)
    write_cascade_capture(tmp_path, frames[3:], SMALL, CHIP, timestamps_us=stamps[3:], segment=1)
    cap = CascadeCapture(tmp_path, SMALL, CHIP)
    assert len(cap) == 4
    assert [cap.location(i) for i in range(4)] == [(0, 1), (0, 2), (1, 1), (1, 2)]
    for pos, src in enumerate([1, 2, 4, 5]):
        np.testing.assert_array_equal(cap.read(None, pos), quantised(frames[src]))
    assert cap.time_source == "timestamps"
    np.testing.assert_allclose([i.time_s for i in cap.frame_infos()], [0.0, 0.1, 0.3, 0.4])
    assert len(CascadeCapture(tmp_path, SMALL, CHIP, skip_first_frame=False)) == 6


def test_reads_stream_one_device_frame_at_a_time(tmp_path, monkeypatch):
    frames = random_frames(3, SMALL, MMWCAS, seed=4)
    write_cascade_capture(tmp_path, frames, SMALL, MMWCAS)
    calls = []
    real = np.fromfile

    def spy(file, dtype=float, count=-1, sep="", offset=0, **kw):
        calls.append((Path(file).name, count, offset))
        return real(file, dtype=dtype, count=count, sep=sep, offset=offset, **kw)

    monkeypatch.setattr(cascade.np, "fromfile", spy)
    cap = CascadeCapture(tmp_path, SMALL, MMWCAS, skip_first_frame=False)
    assert calls == []                                     # opening reads no sample data
    cap.read(None, 2)
    fb = device_frame_bytes(SMALL, MMWCAS)
    assert sorted(calls) == sorted((f"{n}_0000_data.bin", fb // 2, 2 * fb) for n in MMWCAS.device_names)


def test_all_zero_device_is_readable(tmp_path):
    frames = random_frames(1, SMALL, MMWCAS, seed=5)
    frames[0][:, :, MMWCAS.device_channels(2)] = 0
    write_cascade_capture(tmp_path, frames, SMALL, MMWCAS)
    got = CascadeCapture(tmp_path, SMALL, MMWCAS, skip_first_frame=False).read(None, 0)
    assert not got[:, :, MMWCAS.device_channels(2)].any()
    assert got[:, :, MMWCAS.device_channels(1)].any()


def test_labels_come_from_recording_name_or_stay_unknown(tmp_path):
    write_cascade_capture(tmp_path / "yaw0", random_frames(2, SMALL, CHIP), SMALL, CHIP)
    cap = CascadeCapture(tmp_path / "yaw0", SMALL, CHIP)
    assert cap.recordings() == ["misalignment1"]
    info = cap.frame_infos("yaw0")[0]
    assert (info.fault, info.severity) == (int(Fault.MISALIGNMENT), 1) and np.isnan(info.ego_speed_m_s)
    write_cascade_capture(tmp_path / "lot7", random_frames(2, SMALL, CHIP), SMALL, CHIP)
    other = CascadeCapture(tmp_path / "lot7", SMALL, CHIP, ego_speed_m_s=1.5)
    assert (other.fault, other.severity) == (-1, -1) and other.frame_infos()[0].ego_speed_m_s == 1.5
    assert isinstance(other, FrameSource)


# --- bad input: each names the offending file ----------------------------------------------

def _capture(tmp_path, n=3):
    write_cascade_capture(tmp_path, random_frames(n, SMALL, MMWCAS, seed=6), SMALL, MMWCAS)
    return tmp_path


def _patch_header(path: Path, **fields):
    raw = bytearray(path.read_bytes())
    names = ("tag", "version", "flags", "n_frames", "size")
    vals = dict(zip(names, struct.unpack_from(HEADER_FORMAT, raw)))
    vals.update(fields)
    struct.pack_into(HEADER_FORMAT, raw, 0, *(vals[n] for n in names))
    path.write_bytes(bytes(raw))


def _patch_entry(path: Path, k: int, index: int, value: int):
    raw = bytearray(path.read_bytes())
    f = list(struct.unpack_from(ENTRY_FORMAT, raw, HEADER_BYTES + k * ENTRY_BYTES))
    f[index] = value
    struct.pack_into(ENTRY_FORMAT, raw, HEADER_BYTES + k * ENTRY_BYTES, *f)
    path.write_bytes(bytes(raw))


def _truncate(path: Path, n_bytes: int):
    data = path.read_bytes()
    path.write_bytes(data[:-n_bytes])


BAD_CASES = {
    "truncated_data": (lambda d: _truncate(d / "slave1_0000_data.bin", 100), "slave1_0000_data.bin", "announces"),
    "header_size_mismatch": (lambda d: _patch_header(d / "master_0000_idx.bin", size=123), "master_0000_data.bin",
                             "123-byte"),
    "data_not_frames_times_bytes": (lambda d: (_truncate(d / "slave2_0000_data.bin", 100),
                                               _patch_header(d / "slave2_0000_idx.bin",
                                                             size=(d / "slave2_0000_data.bin").stat().st_size)),
                                    "slave2_0000_data.bin", "expected 3 frames"),
    "wrong_tag": (lambda d: _patch_header(d / "slave3_0000_idx.bin", tag=0xDEADBEEF), "slave3_0000_idx.bin",
                  "tag must be"),
    "wrong_version": (lambda d: _patch_header(d / "master_0000_idx.bin", version=2), "master_0000_idx.bin",
                      "version must be 1; found 2"),
    "frame_count_vs_entries": (lambda d: _truncate(d / "slave1_0000_idx.bin", ENTRY_BYTES), "slave1_0000_idx.bin",
                               "announces 3 frames"),
    "missing_device_file": (lambda d: (d / "slave2_0000_data.bin").unlink(), "slave2_0000_data.bin", "missing data"),
    "missing_index_file": (lambda d: (d / "master_0000_idx.bin").unlink(), "master_0000_idx.bin", "missing idx"),
    "entry_size": (lambda d: _patch_entry(d / "slave3_0000_idx.bin", 1, 9, 77), "slave3_0000_idx.bin",
                   "entry 1: frame size"),
    "entry_offset": (lambda d: _patch_entry(d / "slave1_0000_idx.bin", 2, 11, 5), "slave1_0000_idx.bin",
                     "entry 2: frame offset"),
    "entry_tag": (lambda d: _patch_entry(d / "master_0000_idx.bin", 0, 0, 0x1234), "master_0000_idx.bin",
                  "entry 0: tag"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_capture_raises_data_error_naming_the_file(tmp_path, case):
    damage, fname, phrase = BAD_CASES[case]
    folder = _capture(tmp_path)
    damage(folder)
    with pytest.raises(DataError) as err:
        CascadeCapture(folder, SMALL, MMWCAS)
    assert fname in str(err.value) and phrase in str(err.value)


def test_devices_with_different_frame_counts_are_rejected(tmp_path):
    frames = random_frames(3, SMALL, CHIP)
    write_cascade_capture(tmp_path / "a", frames, SMALL, CHIP)
    two = CascadeGeometry(n_devices=2, rx_per_device=4, rx_az=tuple(range(8)), rx_el=(0,) * 8,
                          tx_az=(0, 4, 2, 0, 4, 2), tx_el=(0,) * 6, tx_order=(1, 2, 3),
                          device_names=("master", "slave1"))
    wide = random_frames(3, SMALL, two)
    write_cascade_capture(tmp_path / "b", wide, SMALL, two)
    write_cascade_capture(tmp_path / "c", wide[:2], SMALL, two)
    for n in ("data", "idx"):
        (tmp_path / "c" / f"slave1_0000_{n}.bin").replace(tmp_path / "b" / f"slave1_0000_{n}.bin")
    with pytest.raises(DataError, match=r"same number of frames; found \{'master': 3, 'slave1': 2\}"):
        CascadeCapture(tmp_path / "b", SMALL, two)


def test_profile_that_disagrees_with_file_sizes_is_rejected(tmp_path):
    _capture(tmp_path)
    (tmp_path / "capture.mmwave.json").unlink()
    bigger = ChirpProfile(n_samples=32, n_loops=4, adc_start_s=1e-6)
    with pytest.raises(DataError, match=r"master_0000_data.bin.*expected 3 frames x"):
        CascadeCapture(tmp_path, bigger, MMWCAS)


def test_empty_folder_names_expected_files(tmp_path):
    with pytest.raises(DataError, match="master_0000_data.bin"):
        CascadeCapture(tmp_path, SMALL, MMWCAS)


def test_writer_rejects_wrong_shape_and_leaves_no_files(tmp_path):
    bad = [np.zeros((4, 16, 96), np.complex64)]
    with pytest.raises(DataError, match=r"\(4, 16, 192\)"):
        write_cascade_capture(tmp_path, bad, SMALL, MMWCAS)
    assert list(tmp_path.iterdir()) == []


def test_index_header_and_entries_match_documented_layout(tmp_path):
    write_cascade_capture(tmp_path, random_frames(2, SMALL, MMWCAS), SMALL, MMWCAS, timestamps_us=[5, 9])
    raw = (tmp_path / "slave2_0000_idx.bin").read_bytes()
    assert len(raw) == 24 + 2 * 48 and raw[:4] == b"bckt"
    ix = read_index(tmp_path / "slave2_0000_idx.bin")
    fb = device_frame_bytes(SMALL, MMWCAS)
    assert (ix.n_frames, ix.data_size) == (2, 2 * fb)
    assert [e.device for e in ix.entries] == [2, 2] and ix.timestamps.tolist() == [5, 9]
    assert [e.offset for e in ix.entries] == [0, fb]
    assert device_frame_bytes(ChirpProfile(), MMWCAS) == 3_145_728


def test_identity_names_the_content_not_the_folder(tmp_path):
    a = _capture(tmp_path / "a")
    ident = CascadeCapture(a, SMALL, MMWCAS).identity()
    a.rename(tmp_path / "moved")
    assert CascadeCapture(tmp_path / "moved", SMALL, MMWCAS).identity() == ident                 # a moved capture keeps it
    write_cascade_capture(tmp_path / "b", random_frames(3, SMALL, MMWCAS, seed=7), SMALL, MMWCAS)
    assert CascadeCapture(tmp_path / "b", SMALL, MMWCAS).identity() != ident                     # another capture does not
    assert CascadeCapture(tmp_path / "moved", SMALL, MMWCAS, skip_first_frame=False).identity() != ident
