"""Physics-based simulator of Rad-R-like cascade recordings.

- :mod:`.fmcw`      FMCW IF synthesis (TDM-MIMO chirp timing, radar equation, noise, int16 ADC)
- :mod:`.scene`     parking-lot scenes, ego motion, mounting and calibration nuisance
- :mod:`.faults`    vibration, yaw misalignment, radome blockage, receiver degradation
- :mod:`.campaign`  the nine recordings as a ``FrameSource`` (``SimulatedCampaign``)
- :mod:`.compound`  simultaneous faults: counterfactual renderings of a healthy drive (``CompoundSession``)
"""
from .campaign import CampaignConfig, RecordingState, SimulatedCampaign, stable_seed
from .faults import FaultConfig, FaultState, FrameEffects, combine_fault_states, draw_fault_state, frame_effects
from .fmcw import (FMCWSynthesizer, LinkBudget, NearFieldReturn, Scatterers, add_noise_and_quantize,
                   gaussian_noise_fast, synthesize_reference)
from .scene import (KIND, KIND_NAMES, CalibrationState, EgoTrack, MountState, SceneConfig, WorldScene, draw_ego_track,
                    draw_world, observe, to_radar_frame)

__all__ = [
    "CampaignConfig", "RecordingState", "SimulatedCampaign", "stable_seed",
    "FaultConfig", "FaultState", "FrameEffects", "combine_fault_states", "draw_fault_state", "frame_effects",
    "FMCWSynthesizer", "LinkBudget", "NearFieldReturn", "Scatterers", "add_noise_and_quantize",
    "gaussian_noise_fast", "synthesize_reference",
    "KIND", "KIND_NAMES", "CalibrationState", "EgoTrack", "MountState", "SceneConfig", "WorldScene",
    "draw_ego_track", "draw_world", "observe", "to_radar_frame",
]
