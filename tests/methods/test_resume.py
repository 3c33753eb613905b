"""Per-epoch training state: an interrupted fit resumes to exactly the uninterrupted result."""
import random

import numpy as np
import pytest
import torch

from methods_synth import make_fitdata, make_frameset
from scorelm.errors import DataError
from scorelm.methods import registry
from scorelm.methods import resume as resume_mod
from scorelm.methods.resume import ResumeFile, TrainingState


class _Stop(Exception):
    pass


def _toy(seed=0):
    torch.manual_seed(seed), np.random.seed(seed), random.seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4), torch.nn.Dropout(0.3),
                                torch.nn.Linear(4, 1))
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=12)
    return model, opt, sched, np.random.default_rng(seed), torch.Generator().manual_seed(seed)


def _train(resume, epochs=4, stop_after=None):
    """A loop drawing from every kind of randomness a fit may use; returns (model, history)."""
    model, opt, sched, rng, gen = _toy()
    state = TrainingState(resume, modules={"model": model}, optimizers={"opt": opt}, schedulers={"sched": sched},
                          generators={"rng": rng, "gen": gen})
    start, history = state.restore()
    for epoch in range(start, epochs):
        model.train()
        for _ in range(3):
            x = torch.from_numpy(rng.normal(size=(8, 3)).astype(np.float32)) + torch.randn(8, 3, generator=gen)
            x = x * (1 + 0.1 * random.random()) + float(np.random.rand())        # python and numpy globals
            loss = model(x).pow(2).mean()                                          # dropout: torch global RNG
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
        history.append(float(loss.detach()))
        if epoch + 1 < epochs:
            state.save(epoch + 1, history)
        if stop_after == epoch + 1:
            raise _Stop
    state.finish()
    return model, history, state


def _globals():
    return torch.get_rng_state(), np.random.get_state()[1].copy(), random.getstate()


def test_a_resumed_loop_ends_with_the_uninterrupted_weights_history_and_rng_streams(tmp_path):
    whole, h_whole, _ = _train(None)
    g_whole = _globals()
    res = ResumeFile(tmp_path / "job.pt", {"job": "toy"})
    with pytest.raises(_Stop):
        _train(res, stop_after=2)
    assert res.path.is_file() and not list(tmp_path.glob(".*"))
    resumed, h_resumed, state = _train(res)
    assert state.resumed.epochs == 2 and not res.path.exists()
    assert h_resumed == h_whole
    for (k, a), b in zip(whole.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k                                            # BatchNorm buffers included
    g_resumed = _globals()                                                     # the global streams end alike
    assert torch.equal(g_whole[0], g_resumed[0]) and np.array_equal(g_whole[1], g_resumed[1])
    assert g_whole[2] == g_resumed[2]


def test_a_resume_restores_the_global_streams_whatever_the_process_drew_before(tmp_path):
    res = ResumeFile(tmp_path / "job.pt", {"job": "toy"})
    with pytest.raises(_Stop):
        _train(res, stop_after=1)
    saved = _globals()
    model, opt, sched, rng, gen = _toy(seed=5)                                  # other globals, other weights
    torch.rand(7), np.random.rand(7), random.random()
    TrainingState(res, modules={"model": model}, optimizers={"opt": opt}, schedulers={"sched": sched},
                  generators={"rng": rng, "gen": gen}).restore()
    now = _globals()
    assert torch.equal(now[0], saved[0]) and np.array_equal(now[1], saved[1]) and now[2] == saved[2]


def test_epoch_done_reports_progress_and_saves_all_but_the_last_epoch(tmp_path, monkeypatch):
    saved, seen = [], []
    monkeypatch.setattr(TrainingState, "save", lambda self, done, history: saved.append(done))
    state = TrainingState(ResumeFile(tmp_path / "p.pt", {}), epochs=3, progress=lambda d, t: seen.append((d, t)))
    for k in (1, 2, 3):
        state.epoch_done(k, [])
    assert saved == [1, 2] and seen == [(1, 3), (2, 3), (3, 3)]


class _Clock:
    """A stand-in clock whose reading the test sets (no real time is read)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_a_resumed_state_adds_the_earlier_sittings_training_seconds(tmp_path):
    res, clock, cpu = ResumeFile(tmp_path / "s.pt", {"job": "clock"}), _Clock(), _Clock()
    first = TrainingState(res, epochs=3, clock=clock, cpu_clock=cpu)
    first.restore()
    clock.now, cpu.now = 10.0, 6.0
    first.epoch_done(1, [1])
    clock.now, cpu.now = 25.0, 15.0
    first.epoch_done(2, [1, 2])                      # a sitting that stops here spent 25 s (15 CPU s) on 2 epochs
    clock.now, cpu.now = 1000.0, 40.0                # the pause between sittings is not training time
    second = TrainingState(res, epochs=3, clock=clock, cpu_clock=cpu)
    assert second.restore() == (2, [1, 2]) and second.resumed == resume_mod.Resumed(2, 25.0, cpu_seconds=15.0)
    clock.now, cpu.now = 1007.0, 44.0
    second.save(3, [1, 2, 3])
    assert TrainingState(res, clock=clock, cpu_clock=cpu).restore()[0] == 3
    state = torch.load(res.path, weights_only=True)
    assert state["seconds"] == 32.0 and state["cpu_seconds"] == 19.0
    assert TrainingState(None).resumed == resume_mod.Resumed(0, 0.0, cpu_seconds=0.0)


def test_a_paused_sitting_counts_its_wait_in_wall_seconds_but_not_in_cpu_seconds(tmp_path):
    res, clock, cpu = ResumeFile(tmp_path / "p.pt", {"job": "pause"}), _Clock(), _Clock()
    state = TrainingState(res, epochs=3, clock=clock, cpu_clock=cpu)
    state.restore()
    clock.now, cpu.now = 3600.0 + 30.0, 30.0          # an hour stopped (kill -STOP) inside a 30 s epoch
    state.epoch_done(1, [1])
    restored = TrainingState(res, clock=clock, cpu_clock=cpu)
    restored.restore()
    assert (restored.resumed.seconds, restored.resumed.cpu_seconds) == (3630.0, 30.0)


def test_a_state_written_without_seconds_resumes_with_unknown_earlier_seconds(tmp_path):
    res = ResumeFile(tmp_path / "old.pt", {"job": "old"})
    TrainingState(res).save(1, [0.5])
    state = torch.load(res.path, weights_only=True)
    del state["seconds"], state["cpu_seconds"]        # the layout before the seconds were kept
    torch.save(state, res.path)
    restored = TrainingState(res)
    assert restored.restore() == (1, [0.5]) and restored.resumed == resume_mod.Resumed(1, None, cpu_seconds=None)
    restored.save(2, [0.5, 0.4])
    again = torch.load(res.path, weights_only=True)
    assert again["seconds"] is None and again["cpu_seconds"] is None


def test_a_state_keeps_the_devices_of_every_sitting_in_order_of_first_use(tmp_path):
    res = ResumeFile(tmp_path / "dev.pt", {"job": "devices"})
    model = torch.nn.Linear(2, 1)
    TrainingState(res, modules={"m": model}).save(1, [0.5])
    state = torch.load(res.path, weights_only=True)
    assert state["devices"] == ["cpu"]
    state["devices"] = ["cuda:0"]                     # as if the first sitting had trained on a GPU
    torch.save(state, res.path)
    second = TrainingState(res, modules={"m": model})
    assert second.restore()[0] == 1 and second.resumed.devices == ("cuda:0",)
    second.save(2, [0.5, 0.4])
    assert torch.load(res.path, weights_only=True)["devices"] == ["cuda:0", "cpu"]
    del state["devices"]                              # the layout before devices were kept
    torch.save(state, res.path)
    old = TrainingState(res, modules={"m": model})
    assert old.restore()[0] == 1 and old.resumed.devices == ()


def test_without_a_resume_file_the_state_does_nothing(tmp_path):
    model, _, state = _train(None)
    assert state.path is None and state.resumed.epochs == 0 and not list(tmp_path.iterdir())


def test_a_state_of_another_fit_a_damaged_one_or_one_missing_a_part_is_refused_by_file_name(tmp_path):
    res = ResumeFile(tmp_path / "job.pt", {"job": "toy", "seed": 1})
    with pytest.raises(_Stop):
        _train(res, stop_after=1)
    with pytest.raises(DataError, match=r"job\.pt.*another fit.*'seed': 2.*delete it"):
        _train(ResumeFile(res.path, {"job": "toy", "seed": 2}))
    model, opt, sched, rng, gen = _toy()
    with pytest.raises(DataError, match=r"job\.pt.*lacks module 'other'"):
        TrainingState(res, modules={"model": model, "other": model}).restore()
    res.path.write_bytes(b"\x00 truncated")
    with pytest.raises(DataError, match=r"job\.pt.*cannot read"):
        _train(res)
    with pytest.raises(TypeError, match="cannot keep the state"):
        TrainingState(res, generators={"bad": random.Random(0)})


def test_fingerprints_compare_equal_after_the_round_trip_through_the_file(tmp_path):
    res = ResumeFile(tmp_path / "job.pt", {"shape": (2, 3), "nested": {"t": (1, [2, (3,)])}})
    assert res.fingerprint == {"format": resume_mod.FORMAT, "shape": [2, 3], "nested": {"t": [1, [2, [3]]]}}
    with pytest.raises(_Stop):
        _train(res, stop_after=1)
    _train(res)                                                                # accepted: no error


def _interrupt_after_first_save(monkeypatch):
    real = TrainingState.save

    def save_then_stop(self, epochs_done, history):
        real(self, epochs_done, history)
        raise _Stop
    monkeypatch.setattr(TrainingState, "save", save_then_stop)


COMPETITORS = ["rdcnn", "coral", "mixstyle", "darm", "dddg", "bdc", "dwcn"]


@pytest.mark.parametrize("name", COMPETITORS)
def test_an_interrupted_competitor_fit_resumes_to_the_uninterrupted_scores(name, tmp_path, monkeypatch):
    frames = make_frameset(map_shape=(4, 16, 64) if name == "bdc" else (4, 16, 24))   # BDC's five stages need length
    data = make_fitdata(frames)
    overrides = {"epochs": 3, **({"warmup_fraction": 0.34} if name == "dddg" else {})}   # DDDG: masks from epoch 2
    whole = registry.create(name, profile="ci", **overrides).fit(data, seed=2)
    res = ResumeFile(tmp_path / f"{name}.pt", {"job": name})
    m = registry.create(name, profile="ci", **overrides)
    m.resume = res
    with monkeypatch.context() as mp:
        _interrupt_after_first_save(mp)
        with pytest.raises(_Stop):
            m.fit(data, seed=2)
    assert res.path.is_file()
    resumed = registry.create(name, profile="ci", **overrides)
    resumed.resume = res
    seen = []
    resumed.epoch_progress = lambda done, total: seen.append((done, total))
    resumed.fit(data, seed=2)
    assert resumed.resumed.epochs == 1 and whole.resumed.epochs == 0 and not res.path.exists()
    assert seen == [(2, 3), (3, 3)]                                            # progress after each resumed epoch
    np.testing.assert_array_equal(resumed.scores(frames, data.windows), whole.scores(frames, data.windows))


def test_an_interrupted_radrnet_fit_resumes_to_the_uninterrupted_scores(tmp_path, monkeypatch):
    from test_radrnet import iq_frameset

    fs, _ = iq_frameset()
    data = make_fitdata(fs)
    kw = {"epochs": 3, "frames_per_epoch": 16, "batch_size": 8}
    whole = registry.create("radrnet", profile="ci", **kw).fit(data, seed=1)
    res = ResumeFile(tmp_path / "radrnet.pt", {"job": "radrnet"})
    m = registry.create("radrnet", profile="ci", **kw)
    m.resume = res
    with monkeypatch.context() as mp:
        _interrupt_after_first_save(mp)
        with pytest.raises(_Stop):
            m.fit(data, seed=1)
    resumed = registry.create("radrnet", profile="ci", **kw)
    resumed.resume = res
    resumed.fit(data, seed=1)
    assert resumed.resumed.epochs == 1
    np.testing.assert_array_equal(resumed.scores(fs, data.windows), whole.scores(fs, data.windows))
