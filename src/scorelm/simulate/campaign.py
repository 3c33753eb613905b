"""The simulated Rad-R campaign: nine recordings as a :class:`scorelm.recordings.FrameSource`.

Randomness is layered so that any frame can be regenerated alone:

- campaign seed -> the board's own calibration (shared: all captures used one radar), the lot's
  static layout (``shared_site``), the one drive every capture replays (``shared_drive``), the one
  mounting and calibration drift every capture keeps (``shared_setup``) and each fault's placement
  of its severities (``faults.nested_placements``);
- (campaign seed, recording name) -> recording seed by a stable hash -> scene, ego track,
  speed stream, mounting micro-offsets, calibration drift, fault state;
- (recording seed, position) -> the frame's own generator -> thermal noise, scintillation,
  vibration phase, foil jitter.

``read(rec, i)`` therefore returns the same frame for the same (seed, recording, position)
whatever order frames are read in, and consumers may regenerate IQ instead of storing it.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import DataError
from ..profiles import check_profile
from ..radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, CascadeGeometry, ChirpProfile
from ..recordings import RECORDING_NAMES, FrameInfo, canonical_name, recording_spec
from .faults import FaultConfig, FaultState, combine_fault_states, draw_fault_state, frame_effects
from .fmcw import FMCWSynthesizer, LinkBudget, Scatterers, add_noise_and_quantize
from .scene import (CalibrationState, EgoTrack, MountState, SceneConfig, WorldScene, draw_board_calibration,
                    draw_calibration_drift, draw_ego_track, draw_mount_offsets, draw_world, observe)


def stable_seed(*parts) -> int:
    """A 63-bit seed from the parts' text, stable across processes and Python versions."""
    h = hashlib.blake2b("\x1f".join(str(p) for p in parts).encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") >> 1


@dataclass(frozen=True)
class CampaignConfig:
    """Size and physics of a simulated campaign."""

    frames_per_recording: int = 100          # quick profile; paper: the cache's 200 frames per capture
    frame_interval_s: float = 0.3            # the cache's nominal 10/3 Hz (paper "Observation units")
    profile: ChirpProfile = DEFAULT_PROFILE  # Rad-R / TI cascade imaging profile
    geometry: CascadeGeometry = DEFAULT_GEOMETRY
    max_scatterers: int = 128                # strongest visible returns kept per frame (compute bound)
    recording_names: tuple[str, ...] = RECORDING_NAMES   # the paper's nine recordings
    scene: SceneConfig = field(default_factory=SceneConfig)
    link: LinkBudget = field(default_factory=LinkBudget)
    faults: FaultConfig = field(default_factory=FaultConfig)
    exact_noise: bool = False                # True: Generator.standard_normal noise (reference twin)
    shared_site: bool = True                 # one lot for all captures (Rad-R is a single-session dataset)
    # A controlled session beyond Rad-R: every capture replays one drive (the same creep/stop speed
    # profile and speed record, as on a test track driven to a script), so the recordings differ only
    # by the fault, the lot's changes, mounting micro-offsets, calibration drift and noise. Rad-R's
    # captures were driven separately (False).
    shared_drive: bool = False
    # A controlled session beyond Rad-R: the sensor is neither re-mounted nor re-powered between
    # captures, so every capture keeps one mounting micro-offset (yaw and pitch, 0.3 deg sigma) and one
    # calibration drift (RX/TX gains 0.3/0.2 dB, phases 6 deg per antenna plus 10 deg per device, DC
    # offsets, noise figure), drawn once from the campaign seed. A misalignment fault's yaw still adds
    # to the shared mount. Rad-R's captures each have their own (False).
    shared_setup: bool = False

    def __post_init__(self) -> None:
        if self.frames_per_recording < 1:
            raise ValueError(f"CampaignConfig.frames_per_recording must be >= 1; got {self.frames_per_recording}")
        if not self.frame_interval_s > 0:
            raise ValueError(f"CampaignConfig.frame_interval_s must be positive; got {self.frame_interval_s}")
        if self.max_scatterers < 1:
            raise ValueError(f"CampaignConfig.max_scatterers must be >= 1; got {self.max_scatterers}")
        names = tuple(canonical_name(n) for n in self.recording_names)
        if len(set(names)) != len(names):
            raise ValueError(f"CampaignConfig.recording_names has duplicates: {self.recording_names}")
        object.__setattr__(self, "recording_names", names)

    @classmethod
    def for_profile(cls, name: str, **overrides) -> "CampaignConfig":
        """ci: 24 full-size frames per recording (real downstream shapes, seconds per recording; 24 frames
        keep at least one clean ten-frame window in every recording, so every ci fold has source
        windows of every class);
        quick: 100 frames; paper: 200 frames (the cache's 200 per capture), 10-frame quality run."""
        check_profile(name)
        if name == "ci":
            # full-size radar so downstream shapes are real; fewer scatterers; a 3-frame quality run
            # (a 10-frame run would leave blockage2 without a ten-frame window)
            base = dict(frames_per_recording=24, max_scatterers=64,
                        faults=FaultConfig(zero_device_frames=3))
        elif name == "quick":
            base = dict(frames_per_recording=100)
        else:
            base = dict(frames_per_recording=200)
        base.update(overrides)
        return cls(**base)


# Fields added after campaigns had been archived under their identities: they enter the identity only
# when set away from their defaults.
_LATER_FIELDS: tuple[str, ...] = ("shared_drive", "faults.nested_placements", "shared_setup")


@dataclass
class RecordingState:
    """Everything drawn once per recording."""

    name: str
    seed: int
    track: EgoTrack
    world: WorldScene
    mount: MountState            # micro-offsets plus the fault's yaw
    calibration: CalibrationState
    fault: FaultState


class SimulatedCampaign:
    """Simulated Rad-R recordings; implements ``FrameSource``."""

    def __init__(self, config: CampaignConfig | None = None, seed: int = 0):
        self.config = config or CampaignConfig()
        self.seed = int(seed)
        self.synth = FMCWSynthesizer(self.config.profile, self.config.geometry, self.config.link)
        board_rng = np.random.default_rng([stable_seed("board", self.seed)])
        self.board = draw_board_calibration(self.config.geometry, board_rng)
        self._states: dict[str, RecordingState] = {}

    @property
    def profile(self) -> ChirpProfile:
        return self.config.profile

    @property
    def geometry(self) -> CascadeGeometry:
        return self.config.geometry

    def identity(self) -> str:
        """What the frames are: the campaign configuration and seed (recording subsets share frames)."""
        import hashlib
        from dataclasses import asdict, replace

        cfg = asdict(replace(self.config, recording_names=RECORDING_NAMES))
        for path in _LATER_FIELDS:      # at their defaults they leave earlier campaigns' identities as they were
            *sections, name = path.split(".")
            node, default = cfg, CampaignConfig()
            for sec in sections:
                node, default = node[sec], getattr(default, sec)
            if node[name] == getattr(default, name):
                del node[name]
        blob = repr(sorted(cfg.items())) + f"|seed={self.seed}"
        return "simulated:" + hashlib.sha256(blob.encode()).hexdigest()[:16]

    # -- FrameSource --------------------------------------------------------------------------
    def recordings(self) -> list[str]:
        return list(self.config.recording_names)

    def _check(self, recording: str, position: int | None = None) -> str:
        try:
            name = canonical_name(recording)
        except KeyError as e:
            raise DataError("recording", str(e)) from None
        if name not in self.config.recording_names:
            raise DataError("recording", f"{recording!r} is not in this campaign ({', '.join(self.config.recording_names)})")
        if position is not None and not 0 <= int(position) < self.config.frames_per_recording:
            raise DataError("position", f"frame position must be in 0..{self.config.frames_per_recording - 1}; got {position}")
        return name

    def recording_seed(self, recording: str) -> int:
        return stable_seed("recording", self.seed, self._check(recording))

    def state(self, recording: str) -> RecordingState:
        """The recording's scene, track, mount, calibration and fault (drawn once, cached)."""
        name = self._check(recording)
        if name not in self._states:
            cfg = self.config
            seed = self.recording_seed(name)
            spec = recording_spec(name)
            # independent streams per component, so adding a draw to one leaves the others unchanged
            sub = lambda tag: np.random.default_rng([seed, tag])  # noqa: E731
            drive = np.random.default_rng([stable_seed("drive", self.seed)]) if cfg.shared_drive else sub(1)
            track = draw_ego_track(cfg.scene, cfg.frames_per_recording, cfg.frame_interval_s, drive)
            site = np.random.default_rng([stable_seed("site", self.seed)]) if cfg.shared_site else None
            world = draw_world(cfg.scene, track, sub(2), site_rng=site)
            setup = ((lambda tag: np.random.default_rng([stable_seed("setup", self.seed), tag]))  # noqa: E731
                     if cfg.shared_setup else sub)
            micro = draw_mount_offsets(setup(3))
            calib = draw_calibration_drift(self.board, cfg.geometry, setup(4))
            # the fault's own placement stream, shared by its severities (FaultConfig.nested_placements)
            placement = (np.random.default_rng([stable_seed("placement", self.seed, spec.fault.name)])
                         if cfg.faults.nested_placements else None)
            fault = draw_fault_state(spec.fault, spec.severity, name, cfg.geometry, cfg.frames_per_recording,
                                     cfg.faults, sub(5), placement=placement)
            mount = replace(micro, yaw_rad=micro.yaw_rad + fault.yaw_rad)
            self._states[name] = RecordingState(name, seed, track, world, mount, calib, fault)
        return self._states[name]

    def recording_summary(self, recording: str) -> dict:
        """JSON-ready ground truth of one recording: seed, nuisance and fault parameters (SI units)."""
        st = self.state(recording)
        f = st.fault
        g = self.config.geometry
        return {
            "recording": st.name, "seed": st.seed, "fault": f.fault.label, "severity": f.severity,
            "frames": self.config.frames_per_recording,
            "mount_yaw_deg": float(np.rad2deg(st.mount.yaw_rad)), "mount_pitch_deg": float(np.rad2deg(st.mount.pitch_rad)),
            "fault_yaw_deg": float(np.rad2deg(f.yaw_rad)),
            "vibration_hz": f.vibration_hz, "vibration_amplitude_m": f.vibration_amplitude_m,
            "covered_tx": [int(t) + 1 for t in np.flatnonzero(f.covered_tx)] if f.fault.label == "blockage" else [],
            "covered_rx": [int(r) for r in np.flatnonzero(f.covered_rx)],
            "foil_rx": list(f.foil_rx), "noise_rise_db": f.noise_rise_db,
            "zero_device": g.device_names[f.zero_device] if f.zero_frames else None,
            "zero_frames": list(range(f.zero_start, f.zero_start + f.zero_frames)) if f.zero_frames else [],
            "speed_stream": bool(np.isfinite(st.track.stream_m_s).any()),
            "ego_speed_max_m_s": float(st.track.speed_m_s.max()), "distance_m": float(st.track.position_m[-1]),
            "static_scatterers": int(len(st.world.rcs_m2)), "movers": len(st.world.movers),
        }

    def frame_infos(self, recording: str) -> list[FrameInfo]:
        st = self.state(recording)
        spec = recording_spec(st.name)
        return [FrameInfo(st.name, i, float(st.track.time_s[i]), float(st.track.stream_m_s[i]), int(spec.fault),
                          int(spec.severity), not st.fault.is_zero_frame(i))
                for i in range(self.config.frames_per_recording)]

    def _frame_rng(self, st: RecordingState, position: int, stream: int = 0) -> np.random.Generator:
        """Frame generator; streams 0 scene (scintillation, gait), 1 fault (vibration, foil), 2 noise."""
        return np.random.default_rng([st.seed, 1000, int(position), int(stream)])

    def _scatterers(self, st: RecordingState, position: int, rng: np.random.Generator) -> Scatterers:
        cfg = self.config
        return observe(st.world, float(st.track.position_m[position]), float(st.track.speed_m_s[position]),
                       float(st.track.time_s[position]), st.mount, cfg.profile, cfg.link, cfg.scene, rng,
                       cfg.max_scatterers)

    def scatterers(self, recording: str, position: int) -> Scatterers:
        """Ground truth: the radar-frame scatterers of frame ``position`` (as used by ``read``)."""
        name = self._check(recording, position)
        st = self.state(name)
        return self._scatterers(st, position, self._frame_rng(st, position, 0))

    def read(self, recording: str, index: int, as_int16: bool = False) -> np.ndarray:
        """Frame ``index`` of ``recording``: complex64 (L, S, C) ADC counts (int16 values),
        or int16 (L, S, C, 2) [I, Q] when ``as_int16``."""
        name = self._check(recording, index)
        st = self.state(name)
        return self._render(st, int(index), st.fault, st.mount, as_int16)

    def read_with_fault(self, recording: str, index: int, fault_from: str, as_int16: bool = False) -> np.ndarray:
        """Counterfactual frame: ``recording``'s scene, calibration and frame draws with the fault of
        ``fault_from`` (e.g. the healthy twin of a faulted frame). ``read_with_fault(r, i, r) == read(r, i)``."""
        name = self._check(recording, index)
        st = self.state(name)
        other = self.state(fault_from).fault
        mount = replace(st.mount, yaw_rad=st.mount.yaw_rad - st.fault.yaw_rad + other.yaw_rad)
        return self._render(st, int(index), other, mount, as_int16)

    def read_with_faults(self, recording: str, index: int, faults_from: tuple[str, ...] | list[str],
                         as_int16: bool = False) -> np.ndarray:
        """Counterfactual frame with simultaneous faults: ``recording``'s scene, calibration and frame draws
        with the faults of every recording in ``faults_from`` acting together
        (:func:`~scorelm.simulate.faults.combine_fault_states`; capture dropouts are not carried).
        ``read_with_faults(r, i, [f])`` equals ``read_with_fault(r, i, f)`` where ``f`` has no dropout."""
        name = self._check(recording, index)
        st = self.state(name)
        fault = combine_fault_states([self.state(f).fault for f in faults_from])
        mount = replace(st.mount, yaw_rad=st.mount.yaw_rad - st.fault.yaw_rad + fault.yaw_rad)
        return self._render(st, int(index), fault, mount, as_int16)

    def _render(self, st: RecordingState, index: int, fault: FaultState, mount: MountState,
                as_int16: bool) -> np.ndarray:
        cfg = self.config
        sc = observe(st.world, float(st.track.position_m[index]), float(st.track.speed_m_s[index]),
                     float(st.track.time_s[index]), mount, cfg.profile, cfg.link, cfg.scene,
                     self._frame_rng(st, index, 0), cfg.max_scatterers)
        fx = frame_effects(fault, index, cfg.profile, cfg.geometry, cfg.link, cfg.faults, self.synth.grids.t_chirp,
                           self._frame_rng(st, index, 1))
        cal = st.calibration.channel_gain(cfg.geometry)
        near = [type(nf)(nf.range_m, nf.channel_amplitude * cal) for nf in fx.near_field]
        frame = self.synth.clean_frame(sc, cal * fx.channel_gain, fx.displacement_m, near)
        noise_std = cfg.link.noise_std_counts * st.calibration.noise_scale * fx.noise_scale
        out = add_noise_and_quantize(frame, noise_std, self._frame_rng(st, index, 2),
                                     st.calibration.channel_dc(cfg.geometry),
                                     cfg.link.adc_full_scale, cfg.exact_noise, as_int16)
        if fx.zero_channels is not None:
            out[:, :, fx.zero_channels] = 0
        return out

    def read_int16(self, recording: str, index: int) -> np.ndarray:
        """Frame as int16 (L, S, C, 2) [I, Q], as the capture card would store it."""
        return self.read(recording, index, as_int16=True)
