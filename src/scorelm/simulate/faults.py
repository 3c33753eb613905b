"""The four Rad-R hardware faults at their two acquisition settings, as physical perturbations.

Each recording's fault is a :class:`FaultState` drawn once from the recording's generator;
:func:`frame_effects` turns it into what one frame's synthesis needs (displacement, channel
gains, noise scaling, near-field returns, zeroed channels). Signatures they produce
(cascade-format "Observed fault signatures"):

- vibration (20 / 40 Hz): a boresight displacement at the true chirp times modulates every
  path's phase by ``4 pi x(t) / lambda`` -> Doppler spreading around every return.
- yaw misalignment (5 / 10 deg): the boresight is turned against the vehicle axis; measured
  azimuth = vehicle-frame azimuth - yaw while the ego-motion Doppler still follows the
  vehicle-frame azimuth -> the Doppler-azimuth relation moves, the RD map barely changes.
- radome blockage (30 / 60 %): a lossy layer over a contiguous part of the aperture
  attenuates (and phase-shifts) the covered antennas, reflects strongly at a few cm range,
  and raises the noise floor.
- receiver degradation (6 / 16, 10 / 16 RX covered by conductive foil): tens of dB loss and
  a phase perturbation on the covered RX; the strongest peak survives on the channel average.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..radar import CascadeGeometry, ChirpProfile
from ..recordings import Fault
from .fmcw import LinkBudget, NearFieldReturn


@dataclass(frozen=True)
class FaultConfig:
    """Physical fault parameters; tuples are (severity 1, severity 2). Units in the names."""

    # Vibration. Rad-R shakes the sensor plate at 20 / 40 Hz. A 0.3 mm displacement amplitude is a
    # typical shaker/bracket stroke: 0.47 g at 20 Hz and 1.9 g at 40 Hz, inside ISO 16750-3
    # vehicle-body vibration levels; its path-phase amplitude 4 pi A / lambda is ~0.97 rad.
    vibration_hz: tuple[float, float] = (20.0, 40.0)
    vibration_amplitude_m: tuple[float, float] = (0.3e-3, 0.3e-3)
    vibration_amplitude_spread: float = 0.15       # +-15 % frame-to-frame stroke variation (bracket compliance)
    vibration_harmonic: float = 0.3                # 2nd harmonic relative amplitude (bracket nonlinearity)
    vibration_broadband_rms: float = 0.2           # broadband (road/engine) displacement rms relative to A
    vibration_broadband_hz: tuple[float, float] = (5.0, 150.0)
    # Yaw misalignment, deg (the acquisition settings).
    yaw_deg: tuple[float, float] = (5.0, 10.0)
    # Radome blockage: covered fraction of the aperture (acquisition settings).
    blockage_fraction: tuple[float, float] = (0.3, 0.6)
    # One-way loss of a ~1 mm wet dirt/mud layer at 77 GHz: several dB (measured wet-soil/slush
    # layers give ~5-10 dB per mm); 8 dB nominal, +-2 dB for uneven thickness -> 12-20 dB two-way
    # on a channel whose TX and RX are both covered.
    blockage_loss_db: float = 8.0
    blockage_loss_spread_db: float = 2.0
    # Extra electrical length of the layer: (sqrt(eps_r) - 1) 2 pi d / lambda with eps_r ~ 9-12,
    # d ~ 0.5-1.5 mm -> 1.5-5 rad, random per covered antenna.
    blockage_phase_rad: tuple[float, float] = (1.5, 5.0)
    # Noise-floor rise: the LO phase-noise skirt of the strong layer reflection and the diffuse
    # multiple-bounce re-radiation inside the radome cavity raise the floor seen by all RX; the
    # effect grows with the covered area: +3 / +6 dB.
    blockage_noise_rise_db: tuple[float, float] = (3.0, 6.0)
    # Layer reflection: |Gamma|^2 ~ -10 dB of a wet layer, ~-12 dB antenna-to-antenna coupling in
    # the few-cm near field -> -22 dB relative to TX power on a covered antenna pair, at ~3 cm range
    # (range bin 0-1), then suppressed by the IF high-pass.
    radome_range_m: float = 0.03
    radome_coupling_db: float = -22.0
    healthy_radome_coupling_db: float = -45.0       # clean, half-wave-matched radome: ~-25 dB reflection
    # Receiver degradation: number of RX under conductive foil (acquisition settings).
    degraded_rx: tuple[int, int] = (6, 10)
    # Foil over a patch: ~20-30 dB residual coupling through the edges/gap (not a perfect shield).
    foil_loss_db: tuple[float, float] = (20.0, 30.0)
    foil_phase_jitter_rad: float = 0.15             # frame-to-frame foil flex / gap change (1 sigma)
    # Quality exclusion (paper "Cache and capture exclusions"): ten consecutive blockage frames with
    # one receiving device all zero (a capture-card dropout of that device). The paper does not say
    # which blockage capture; it is placed in blockage2 here, at a seed-chosen start and device.
    zero_device_frames: int = 10
    zero_device_recording: str = "blockage2"
    # Placement of the two severities of blockage and degradation. Rad-R does not say where each
    # layer or foil sat; drawn per recording (False), the two severities may share few antennas. True:
    # the larger severity extends the smaller one, as a person adding more dirt or foil would (the
    # blockage strip grows from the same edge, the 6-RX foil lies inside the 10-RX foil).
    nested_placements: bool = False

    def __post_init__(self) -> None:
        for name in ("blockage_fraction",):
            if not all(0 < f < 1 for f in getattr(self, name)):
                raise ValueError(f"FaultConfig.{name} must lie in (0, 1); got {getattr(self, name)}")
        if self.zero_device_frames < 0:
            raise ValueError(f"FaultConfig.zero_device_frames must be >= 0; got {self.zero_device_frames}")
        from ..recordings import canonical_name
        object.__setattr__(self, "zero_device_recording", canonical_name(self.zero_device_recording))


@dataclass
class FaultState:
    """One recording's fault, drawn once.

    tx_loss/rx_loss   (n_tx_phys,)/(n_rx,) complex one-way amplitude factors of each antenna
    covered_tx/rx     boolean masks of antennas under the blockage layer or foil
    foil_rx           RX indices under foil (degradation); zero_device, zero_start for the quality run
    """

    fault: Fault = Fault.HEALTHY
    severity: int = 0
    yaw_rad: float = 0.0
    vibration_hz: float = 0.0
    vibration_amplitude_m: float = 0.0
    tx_loss: np.ndarray | None = None
    rx_loss: np.ndarray | None = None
    covered_tx: np.ndarray | None = None
    covered_rx: np.ndarray | None = None
    noise_rise_db: float = 0.0
    radome_coupling_db: float = -45.0
    foil_rx: tuple[int, ...] = ()
    zero_device: int = -1
    zero_start: int = -1
    zero_frames: int = 0
    radome_phase: np.ndarray | None = None        # (C,) fixed phase of the layer reflection per channel

    def is_zero_frame(self, position: int) -> bool:
        return self.zero_frames > 0 and self.zero_start <= position < self.zero_start + self.zero_frames


@dataclass
class FrameEffects:
    """What the synthesis of one frame needs from the fault.

    channel_gain   (C,) complex multiplier of far-field paths
    noise_scale    (C,) multiplier of the thermal noise std
    displacement_m (L, n_tx) boresight displacement at the chirp times, m, or None
    near_field     radome returns; zero_channels (C,) bool channels forced to exactly 0, or None
    """

    channel_gain: np.ndarray
    noise_scale: np.ndarray
    displacement_m: np.ndarray | None = None
    near_field: list[NearFieldReturn] = field(default_factory=list)
    zero_channels: np.ndarray | None = None


def aperture_cover(geometry: CascadeGeometry, fraction: float, from_left: bool) -> tuple[np.ndarray, np.ndarray]:
    """TX/RX masks of antennas inside a contiguous strip covering ``fraction`` of the azimuth aperture.

    The strip starts at one edge of the antenna plate (dirt/snow/tape accumulate from an edge).
    Returns (covered_tx (n_tx_phys,), covered_rx (n_rx,)) boolean masks (physical TX order).
    """
    tx = np.asarray(geometry.tx_az, float)
    rx = np.asarray(geometry.rx_az, float)
    lo, hi = min(tx.min(), rx.min()) - 0.5, max(tx.max(), rx.max()) + 0.5
    width = fraction * (hi - lo)
    if from_left:
        return tx < lo + width, rx < lo + width
    return tx > hi - width, rx > hi - width


def foil_receivers(geometry: CascadeGeometry, n_covered: int, rng: np.random.Generator) -> tuple[int, ...]:
    """RX (0-based) under a foil strip: ``n_covered`` adjacent patches in aperture order, start from ``rng``."""
    n_covered = min(int(n_covered), geometry.n_rx)
    order = np.argsort(np.asarray(geometry.rx_az, float), kind="stable")
    start = int(rng.integers(0, geometry.n_rx - n_covered + 1))
    return tuple(sorted(int(r) for r in order[start:start + n_covered]))


def nested_foil_receivers(geometry: CascadeGeometry, counts: tuple[int, ...], severity: int,
                          placement: np.random.Generator) -> tuple[int, ...]:
    """RX under the foil of ``severity`` (1-based) when every smaller foil lies inside every larger one.

    ``placement`` is the fault's own stream, the same for all its severities: it draws where the
    largest strip starts (aperture order), then where each smaller strip sits inside it, so the same
    stream gives nested strips whichever severity asks.
    """
    order = np.argsort(np.asarray(geometry.rx_az, float), kind="stable")
    sizes = sorted({min(int(n), geometry.n_rx) for n in counts}, reverse=True)
    start = int(placement.integers(0, geometry.n_rx - sizes[0] + 1))
    strips = {sizes[0]: start}
    for outer, n in zip(sizes, sizes[1:]):          # each strip inside the next larger one
        strips[n] = strips[outer] + int(placement.integers(0, outer - n + 1))
    n = min(int(counts[severity - 1]), geometry.n_rx)
    a = strips[n]
    return tuple(sorted(int(r) for r in order[a:a + n]))


def draw_fault_state(fault: Fault, severity: int, recording: str, geometry: CascadeGeometry, n_frames: int,
                     cfg: FaultConfig, rng: np.random.Generator,
                     placement: np.random.Generator | None = None) -> FaultState:
    """Draw one recording's fault state. ``severity`` 1 or 2 picks the acquisition setting.

    ``placement``: the fault's own generator, shared by its severities, for ``cfg.nested_placements``
    (the blockage edge and the foil strips come from it; ``rng`` still makes its usual draws, so
    everything else about the recording is as without nesting). Required when nesting is on.
    """
    if cfg.nested_placements and placement is None and fault in (Fault.BLOCKAGE, Fault.DEGRADATION):
        raise ValueError("draw_fault_state: FaultConfig.nested_placements needs the fault's placement generator")
    n_tx, n_rx, C = len(geometry.tx_az), geometry.n_rx, geometry.n_channels
    st = FaultState(Fault(fault), int(severity), radome_coupling_db=cfg.healthy_radome_coupling_db)
    st.tx_loss, st.rx_loss = np.ones(n_tx, complex), np.ones(n_rx, complex)
    st.covered_tx, st.covered_rx = np.zeros(n_tx, bool), np.zeros(n_rx, bool)
    st.radome_phase = rng.uniform(-np.pi, np.pi, C)
    s = int(severity) - 1
    if fault == Fault.VIBRATION:
        st.vibration_hz = cfg.vibration_hz[s]
        st.vibration_amplitude_m = cfg.vibration_amplitude_m[s]
    elif fault == Fault.MISALIGNMENT:
        st.yaw_rad = float(np.deg2rad(cfg.yaw_deg[s]))
    elif fault == Fault.BLOCKAGE:
        from_left = bool(rng.random() < 0.5)
        if cfg.nested_placements:           # one edge for both severities: the larger strip covers the smaller
            from_left = bool(placement.random() < 0.5)
        ctx, crx = aperture_cover(geometry, cfg.blockage_fraction[s], from_left)
        st.covered_tx, st.covered_rx = ctx, crx
        for mask, loss in ((ctx, st.tx_loss), (crx, st.rx_loss)):
            k = int(mask.sum())
            db = cfg.blockage_loss_db + rng.uniform(-cfg.blockage_loss_spread_db, cfg.blockage_loss_spread_db, k)
            loss[mask] = 10 ** (-db / 20) * np.exp(1j * rng.uniform(*cfg.blockage_phase_rad, k))
        st.noise_rise_db = cfg.blockage_noise_rise_db[s]
        st.radome_coupling_db = cfg.radome_coupling_db
    elif fault == Fault.DEGRADATION:
        st.foil_rx = foil_receivers(geometry, cfg.degraded_rx[s], rng)
        if cfg.nested_placements:
            st.foil_rx = nested_foil_receivers(geometry, cfg.degraded_rx, int(severity), placement)
        idx = np.array(st.foil_rx, int)
        st.covered_rx[idx] = True
        st.rx_loss[idx] = 10 ** (-rng.uniform(*cfg.foil_loss_db, idx.size) / 20) * np.exp(
            1j * rng.uniform(-np.pi, np.pi, idx.size))
    if recording == cfg.zero_device_recording and cfg.zero_device_frames > 0:
        st.zero_frames = min(cfg.zero_device_frames, n_frames)
        st.zero_start = int(rng.integers(0, n_frames - st.zero_frames + 1))
        st.zero_device = int(rng.integers(0, geometry.n_devices))
    return st


def combine_fault_states(states: list[FaultState]) -> FaultState:
    """Several recordings' faults acting on one sensor at once (simultaneous faults, beyond the paper).

    Each fault is a physical perturbation of its own part of the chain, so they compose:

    - antenna losses are layers in series: the complex one-way amplitude factors multiply (a dirt
      layer over a receiver under foil loses both, dB add);
    - covered antennas are the union; the layer reflection is the strongest one present
      (``radome_coupling_db`` max) with the first state's per-channel reflection phase;
    - noise-floor rises are independent excess powers: 1 + sum(10**(dB/10) - 1);
    - yaw angles add; at most one state may vibrate (one shaker: two vibrations would need a
      combined displacement spectrum, which no Rad-R setting has);
    - foil receivers are the union;
    - a capture-card dropout (the quality run) is an acquisition event, not a fault: dropped.

    ``fault`` and ``severity`` are the first state's (a FaultState is single-labelled; callers keep
    the component list). One state gives that state without its dropout. ValueError on an empty
    list, two vibrating states, or states of different sizes.
    """
    if not states:
        raise ValueError("combine_fault_states needs at least one fault state")
    vib = [s for s in states if s.vibration_hz > 0]
    if len(vib) > 1:
        raise ValueError(f"combine_fault_states: {len(vib)} vibrating states; at most one shaker can drive the sensor")
    first = states[0]
    shapes = {(s.tx_loss.shape, s.rx_loss.shape) for s in states}
    if len(shapes) != 1:
        raise ValueError(f"combine_fault_states: states of different antenna counts {sorted(shapes)}")
    out = FaultState(first.fault, first.severity, radome_coupling_db=max(s.radome_coupling_db for s in states))
    out.yaw_rad = float(sum(s.yaw_rad for s in states))
    if vib:
        out.vibration_hz, out.vibration_amplitude_m = vib[0].vibration_hz, vib[0].vibration_amplitude_m
    out.tx_loss = np.prod([s.tx_loss for s in states], axis=0)
    out.rx_loss = np.prod([s.rx_loss for s in states], axis=0)
    out.covered_tx = np.logical_or.reduce([s.covered_tx for s in states])
    out.covered_rx = np.logical_or.reduce([s.covered_rx for s in states])
    excess = sum(10 ** (s.noise_rise_db / 10) - 1 for s in states)
    out.noise_rise_db = float(10 * np.log10(1 + excess))
    out.foil_rx = tuple(sorted({r for s in states for r in s.foil_rx}))
    out.radome_phase = None if first.radome_phase is None else first.radome_phase.copy()
    return out


def vibration_displacement(st: FaultState, cfg: FaultConfig, t_chirp: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(L, n_tx) boresight displacement (m) at the chirp times ``t_chirp`` (L, n_tx) s of one frame.

    Fundamental at ``st.vibration_hz`` with a random phase per frame (frames are not synchronous
    with the shaker), a 2nd harmonic and a broadband component of a few random tones.
    """
    a = st.vibration_amplitude_m * (1 + rng.uniform(-cfg.vibration_amplitude_spread, cfg.vibration_amplitude_spread))
    w = 2 * np.pi * st.vibration_hz
    x = a * np.sin(w * t_chirp + rng.uniform(-np.pi, np.pi))
    x += cfg.vibration_harmonic * a * np.sin(2 * w * t_chirp + rng.uniform(-np.pi, np.pi))
    n_tones = 8
    f = rng.uniform(*cfg.vibration_broadband_hz, n_tones)
    amp = cfg.vibration_broadband_rms * st.vibration_amplitude_m * np.sqrt(2.0 / n_tones)
    ph = rng.uniform(-np.pi, np.pi, n_tones)
    x += amp * np.sin(2 * np.pi * f[None, None, :] * t_chirp[..., None] + ph).sum(-1)
    return x


def frame_effects(st: FaultState, position: int, profile: ChirpProfile, geometry: CascadeGeometry,
                  link: LinkBudget, cfg: FaultConfig, t_chirp: np.ndarray, rng: np.random.Generator) -> FrameEffects:
    """Per-frame fault effects (calibration is applied by the caller)."""
    C = geometry.n_channels
    tx = np.asarray(geometry.tx_order) - 1
    rx_loss = st.rx_loss.copy()
    if st.foil_rx:
        idx = np.array(st.foil_rx, int)
        rx_loss[idx] *= np.exp(1j * rng.normal(0, cfg.foil_phase_jitter_rad, idx.size))
    gain = st.tx_loss[tx][geometry.channel_slot] * rx_loss[geometry.channel_rx]
    noise = np.full(C, 10 ** (st.noise_rise_db / 20))
    disp = vibration_displacement(st, cfg, t_chirp, rng) if st.vibration_hz > 0 else None
    # radome/layer reflection: every channel sees the clean-radome level; a covered TX or RX adds the
    # layer reflection in proportion to how much of the pair is covered
    cov = 0.5 * (st.covered_tx[tx][geometry.channel_slot].astype(float) + st.covered_rx[geometry.channel_rx])
    base = link.coupling_amplitude_counts(profile, cfg.healthy_radome_coupling_db)
    layer = link.coupling_amplitude_counts(profile, st.radome_coupling_db) if cov.any() else 0.0
    amp = (base + layer * cov) * np.exp(1j * st.radome_phase)
    near = [NearFieldReturn(cfg.radome_range_m, amp)]
    zero = None
    if st.is_zero_frame(position):
        zero = geometry.channel_device == st.zero_device
    return FrameEffects(gain, noise, disp, near, zero)
