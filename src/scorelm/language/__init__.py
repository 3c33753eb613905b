"""SCORE-LM: the score-to-language maintenance interface.

Frozen SCORE scores r_w (4,) -> :class:`~scorelm.language.projector.ScoreProjector` -> five soft
tokens spliced at the ``<radar>`` placeholder of the user turn -> frozen causal LM with rank-8 LoRA
-> greedy guidance text -> :func:`~scorelm.language.judge.judge_fault` and the unsupported-observation
rules of :mod:`~scorelm.language.guard`.

Modules: backbone (loading, registry, tiny test model), projector, prompts (chat + splice),
qa_data (ScoredWindow, templates, question sets), train (joint projector + LoRA training,
checkpoints), generate (cached greedy decoding, LoRA-removed control), judge, guard, renderer,
evaluate (maintenance evaluation and projector study).
"""
from scorelm.language.backbone import (BACKBONES, Backbone, BackboneSpec, BackboneUnavailable, default_backbone_path,
                                       load_backbone, tiny_backbone, tiny_llama)
from scorelm.language.evaluate import (LanguageEvalConfig, run_maintenance_evaluation, run_projector_study,
                                       synthetic_fold_windows)
from scorelm.language.generate import Answer, generate_answer
from scorelm.language.guard import guard_answer, unsupported_observations
from scorelm.language.judge import judge_fault, summarize
from scorelm.language.projector import ProjectorConfig, ScoreProjector
from scorelm.language.qa_data import GUIDANCE, ScoredWindow
from scorelm.language.renderer import render_answer
from scorelm.language.train import LanguageInterface, LMTrainConfig, lm_info, load_interface, train_interface

__all__ = ["BACKBONES", "Backbone", "BackboneSpec", "BackboneUnavailable", "default_backbone_path", "load_backbone",
           "tiny_backbone", "tiny_llama", "LanguageEvalConfig", "run_maintenance_evaluation", "run_projector_study",
           "synthetic_fold_windows", "Answer", "generate_answer", "guard_answer", "unsupported_observations",
           "judge_fault", "summarize", "ProjectorConfig", "ScoreProjector", "GUIDANCE", "ScoredWindow",
           "render_answer", "LanguageInterface", "LMTrainConfig", "lm_info", "load_interface", "train_interface"]
