"""Simultaneous faults: composing fault states, counterfactual frames and the CompoundSession source."""
from dataclasses import replace

import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.recordings import Fault, FrameSource
from scorelm.simulate import CampaignConfig, SimulatedCampaign, combine_fault_states, frame_effects
from scorelm.simulate.compound import CompoundSession, components_of, compound_name

from simulate_helpers import TINY_PROFILE


@pytest.fixture(scope="module")
def tiny():
    cfg = CampaignConfig(profile=TINY_PROFILE, max_scatterers=48, frames_per_recording=12)
    return SimulatedCampaign(cfg, seed=3)


def test_combined_faults_multiply_losses_unite_covers_and_add_noise_powers(tiny):
    b, d, m = (tiny.state(r).fault for r in ("blockage1", "degradation1", "misalignment2"))
    st = combine_fault_states([b, d, m])
    np.testing.assert_allclose(st.rx_loss, b.rx_loss * d.rx_loss * m.rx_loss)
    np.testing.assert_allclose(st.tx_loss, b.tx_loss * d.tx_loss)
    np.testing.assert_array_equal(st.covered_rx, b.covered_rx | d.covered_rx)
    assert st.foil_rx == d.foil_rx and st.yaw_rad == pytest.approx(m.yaw_rad)
    assert st.radome_coupling_db == b.radome_coupling_db > d.radome_coupling_db
    # one noise source: its own rise; two independent +3 dB rises: 10 log10(1 + 2 (10**0.3 - 1)) ~ 4.8 dB
    assert st.noise_rise_db == pytest.approx(b.noise_rise_db)
    two = combine_fault_states([b, replace(b)])
    assert two.noise_rise_db == pytest.approx(10 * np.log10(1 + 2 * (10 ** (b.noise_rise_db / 10) - 1)))
    assert st.fault == Fault.BLOCKAGE and st.severity == 1        # single-labelled: the first component


def test_a_capture_dropout_is_not_a_fault_and_two_shakers_are_refused(tiny):
    blk2 = tiny.state("blockage2").fault
    assert blk2.zero_frames > 0
    alone = combine_fault_states([blk2])
    assert alone.zero_frames == 0 and not alone.is_zero_frame(blk2.zero_start)
    np.testing.assert_array_equal(alone.rx_loss, blk2.rx_loss)
    with pytest.raises(ValueError, match="shaker"):
        combine_fault_states([tiny.state("vibration1").fault, tiny.state("vibration2").fault])
    with pytest.raises(ValueError, match="at least one"):
        combine_fault_states([])


def test_the_synthesis_sees_the_product_of_the_channel_gains(tiny):
    cfg = replace(tiny.config.faults, foil_phase_jitter_rad=0.0)      # no per-frame foil draw: gains are exact
    states = [tiny.state(r).fault for r in ("blockage1", "degradation1")]
    t = tiny.synth.grids.t_chirp

    def gain(st):
        return frame_effects(st, 0, tiny.profile, tiny.geometry, tiny.config.link, cfg, t,
                             np.random.default_rng(0)).channel_gain

    np.testing.assert_allclose(gain(combine_fault_states(states)), gain(states[0]) * gain(states[1]), rtol=1e-12)


def test_one_fault_rendered_alone_is_the_single_fault_counterfactual(tiny):
    np.testing.assert_array_equal(tiny.read_with_faults("healthy", 4, ["degradation1"]),
                                  tiny.read_with_fault("healthy", 4, "degradation1"))
    both = tiny.read_with_faults("healthy", 4, ["blockage1", "degradation1"])
    assert both.shape == tiny.read("healthy", 4).shape
    assert not np.array_equal(both, tiny.read_with_fault("healthy", 4, "blockage1"))


def test_compound_names_are_canonical_and_checked():
    assert compound_name(["blockage_1", "rx1"]) == "blockage1+degradation1"
    assert components_of("blockage1+degradation1") == ("blockage1", "degradation1") and components_of("healthy") == ()
    with pytest.raises(ValueError, match="twice"):
        compound_name(["blockage1", "block1"])
    with pytest.raises(KeyError, match="unknown recording"):
        compound_name(["nothing3"])


def test_a_compound_session_serves_the_healthy_drive_with_each_fault_set(tiny):
    s = CompoundSession(tiny, [("blockage1",), ("blockage1", "degradation1")])
    assert isinstance(s, FrameSource)
    assert s.recordings() == ["healthy", "blockage1", "blockage1+degradation1"]
    infos = s.frame_infos("blockage1+degradation1")
    base = tiny.frame_infos("healthy")
    assert [i.recording for i in infos] == ["blockage1+degradation1"] * len(base)
    assert [i.time_s for i in infos] == [i.time_s for i in base] and all(i.quality_ok for i in infos)
    assert infos[0].fault == Fault.BLOCKAGE
    np.testing.assert_array_equal(s.read("healthy", 2), tiny.read("healthy", 2))
    np.testing.assert_array_equal(s.read("blockage1+degradation1", 2),
                                  tiny.read_with_faults("healthy", 2, ["blockage1", "degradation1"]))
    with pytest.raises(DataError, match="not in this compound session"):
        s.read("degradation1", 0)
    assert s.identity() != CompoundSession(tiny, [("blockage1",)]).identity()
    assert s.identity() == CompoundSession(tiny, [("blockage1",), ("block1", "rx1")]).identity()


@pytest.mark.parametrize("bad,match", [([("healthy", "blockage1")], "healthy is not a fault"),
                                       ([("blockage1", "blockage2")], "two severities")])
def test_a_fault_set_that_cannot_act_at_once_is_refused(tiny, bad, match):
    with pytest.raises(ValueError, match=match):
        CompoundSession(tiny, bad)
