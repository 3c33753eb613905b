"""The encoder-free control: SCORE's directional readout on the raw standardised tokens."""
import dataclasses

import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.methods import registry
from scorelm.methods.base import FitData
from scorelm.methods.score.pretrain import Standardiser

from .methods_synth import LAYOUT, make_fitdata, make_token_frameset as _token_frames

WIDTH = LAYOUT.token_width                    # 566: 512 loop coordinates, then 54 descriptors
T = LAYOUT.temporal_width


def _by_hand(data: FitData, frames, windows, columns=slice(None)):
    """The readout spelled out: standardise, pool valid peaks, window means, healthy-relative cosines."""
    valid = data.frames.tokens[data.frames.mask].astype(np.float64)
    std = valid.std(axis=0)
    mean, scale = valid.mean(axis=0), np.where(std > 1e-6, std, 1.0)

    def windows_z(fs, wins):
        x = (fs.tokens.astype(np.float64) - mean) / scale
        pooled = np.array([x[f][fs.mask[f]].mean(axis=0) for f in range(len(fs))])
        return np.array([pooled[w].mean(axis=0) for w in wins])[:, columns]

    z, labels = windows_z(data.frames, data.windows), data.window_labels
    mu0 = z[labels == 0].mean(axis=0)
    d = np.array([z[labels == c].mean(axis=0) - mu0 for c in (1, 2, 3, 4)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    v = windows_z(frames, windows) - mu0
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v @ d.T


def test_scores_are_the_healthy_relative_cosines_of_pooled_standardised_tokens():
    frames = _token_frames()
    source = frames.subset(np.flatnonzero(frames.recording != "vibration2"))
    target = frames.subset(np.flatnonzero(frames.recording == "vibration2"))
    data = make_fitdata(source)
    m = registry.create("raw_readout", profile="ci").fit(data, seed=0)
    wins = make_fitdata(target).windows
    got = m.scores(target, wins)
    assert got.shape == (len(wins), 4) and m.classes == (1, 2, 3, 4)
    np.testing.assert_allclose(got, _by_hand(data, target, wins), rtol=1e-5, atol=1e-6)
    assert np.all(m.predict(target, wins) == 1)          # the held-out vibration capture points to vibration


@pytest.mark.parametrize("variant, columns", [("physical_only", slice(T, WIDTH)), ("temporal_only", slice(0, T)),
                                              ("no_legacy", slice(0, WIDTH - LAYOUT.n_legacy))])
def test_a_variant_reads_the_input_coordinates_of_scores_ablation_of_that_name(variant, columns):
    frames = _token_frames(where=T)                      # the faults move descriptor coordinates 1-4
    data = make_fitdata(frames)
    m = registry.create("raw_readout", variant=variant).fit(data, seed=0)
    np.testing.assert_allclose(m.scores(frames, data.windows), _by_hand(data, frames, data.windows, columns),
                               rtol=1e-5, atol=1e-6)
    assert m.n_inference_params() == 5 * len(range(WIDTH)[columns])
    assert registry.create("raw_readout", variant=variant).n_inference_params() == m.n_inference_params()   # unfitted
    assert m.config_dict()["variant"] == variant


@pytest.mark.parametrize("group", ["loop_iq", "range_response", "device_amplitudes", "device_snr"])
def test_a_group_variant_reads_exactly_that_coordinate_group_of_the_token(group):
    columns = LAYOUT.token_slices[group]
    frames = _token_frames(where=columns.start - 1)      # faults 1-4 move the group's first four coordinates
    data = make_fitdata(frames)
    m = registry.create("raw_readout", variant=f"only_{group}").fit(data, seed=0)
    np.testing.assert_allclose(m.scores(frames, data.windows), _by_hand(data, frames, data.windows, columns),
                               rtol=1e-5, atol=1e-6)
    assert m.n_inference_params() == 5 * (columns.stop - columns.start)
    assert registry.create("raw_readout", variant=f"only_{group}").n_inference_params() == m.n_inference_params()


def test_a_group_variant_tokens_lack_is_refused_by_name_and_every_group_is_offered_to_the_ablation_grid():
    from scorelm.methods.raw_readout import GROUP_VARIANTS, RawReadoutMethod

    with pytest.raises(DataError, match="no 'rx_spread' coordinates; their groups are loop_iq, range_response"):
        registry.create("raw_readout", variant="only_rx_spread").fit(make_fitdata(_token_frames()), seed=0)
    assert registry.create("raw_readout", variant="only_rx_spread").n_inference_params() == 5 * LAYOUT.n_devices
    assert set(GROUP_VARIANTS) == {f"only_{g}" for g in (*LAYOUT.token_slices, "rx_spread", "tx_spread")}
    assert set(GROUP_VARIANTS) <= set(RawReadoutMethod.variants)


def test_an_unknown_variant_and_tokens_that_fit_no_layout_are_refused():
    with pytest.raises(ValueError, match="variant must be one of.*'gru'"):
        registry.create("raw_readout", variant="gru")
    frames = _token_frames()
    narrow = dataclasses.replace(frames, tokens=frames.tokens[..., :100])
    with pytest.raises(DataError, match="token width 100 does not match the layout's 566"):
        registry.create("raw_readout").fit(make_fitdata(narrow), seed=0)


def test_pooled_inputs_ignore_padded_peaks_and_a_frame_without_peaks_pools_to_zero():
    frames = _token_frames()
    st = Standardiser.fit(frames.tokens, frames.mask)
    mask = frames.mask.copy()
    mask[0] = False
    pooled = st.pooled(frames.tokens, mask)
    x = st.transform(frames.tokens)
    np.testing.assert_allclose(pooled[1], x[1, :2].mean(axis=0), rtol=1e-6)
    assert np.all(pooled[0] == 0)


def test_the_fit_is_the_same_at_every_seed_and_counts_five_rows_of_coefficients():
    frames = _token_frames()
    data = make_fitdata(frames)
    a = registry.create("raw_readout").fit(data, seed=0)
    b = registry.create("raw_readout").fit(data, seed=7)
    np.testing.assert_array_equal(a.scores(frames, data.windows), b.scores(frames, data.windows))
    assert a.n_inference_params() == 5 * WIDTH


def test_scoring_before_fitting_and_a_source_without_healthy_windows_are_refused():
    frames = _token_frames()
    m = registry.create("raw_readout")
    with pytest.raises(RuntimeError, match="call fit"):
        m.scores(frames, make_fitdata(frames).windows)
    no_healthy = frames.subset(np.flatnonzero(frames.labels != 0))
    with pytest.raises(DataError, match="none for classes \\[0\\]"):
        m.fit(make_fitdata(no_healthy), seed=0)


def test_tokens_of_another_width_are_refused_by_name():
    frames = _token_frames()
    m = registry.create("raw_readout").fit(make_fitdata(frames), seed=0)
    narrow = dataclasses.replace(frames, tokens=frames.tokens[..., :4])
    with pytest.raises(DataError, match="token width 566; got 4"):
        m.scores(narrow, make_fitdata(narrow).windows)
