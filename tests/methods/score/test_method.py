import numpy as np
import pytest
from scorelm.methods import registry
from scorelm.methods.score.encoder import VARIANTS
from scorelm.methods.score.method import ScoreMethod


def fit_tiny(fit_split, seed=0, **kw):
    data, tgt, tw, tl = fit_split()
    m = registry.create("score", profile="ci", **{"epochs": 2, "batch_frames": 16, **kw})
    m.fit(data, seed=seed)
    return m, tgt, tw, tl


def test_registry_creates_score_with_four_fault_columns():
    m = registry.create("score", profile="ci")
    assert isinstance(m, ScoreMethod) and m.classes == (1, 2, 3, 4)
    assert m.n_inference_params() == 39_520
    assert registry.create("score", profile="ci", variant="physical_only").n_inference_params() == 16_256 + 640


def test_fit_and_score_separable_held_out_recordings(fit_split):
    m, tgt, tw, tl = fit_tiny(fit_split)
    s = m.scores(tgt, tw)
    assert s.shape == (len(tw), 4) and np.all(np.abs(s) <= 1 + 1e-9)
    assert np.mean(m.predict(tgt, tw) == tl) >= 0.9
    one_frame = [w[:1] for w in tw]                             # same rule at any window length
    assert np.mean(m.predict(tgt, one_frame) == tl) >= 0.75


def test_same_seed_gives_identical_scores(fit_split):
    a, tgt, tw, _ = fit_tiny(fit_split, seed=5)
    b, _, _, _ = fit_tiny(fit_split, seed=5)
    assert np.array_equal(a.scores(tgt, tw), b.scores(tgt, tw))


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v != "full"])
def test_variants_fit_and_score(fit_split, variant):
    m, tgt, tw, tl = fit_tiny(fit_split, variant=variant, epochs=1)
    assert m.scores(tgt, tw).shape == (len(tw), 4)
    assert m.encoder.cfg.variant == variant


@pytest.mark.parametrize("variant", ["full", "physical_only", "temporal_only", "no_legacy"])
def test_variant_inputs_are_the_pooled_tokens_of_just_the_coordinates_its_encoder_reads(fit_split, variant):
    from scorelm.radar import TokenLayout

    m, tgt, _, _ = fit_tiny(fit_split, variant=variant, epochs=1)
    layout = TokenLayout(**tgt.meta["layout"])
    n_seq, width, n_legacy = layout.n_loops * layout.seq_width, layout.token_width, layout.n_legacy
    expected = {"full": range(width), "physical_only": range(n_seq, width), "temporal_only": range(n_seq),
                "no_legacy": range(width - n_legacy)}[variant]
    assert m.input_coordinates().tolist() == list(expected)
    np.testing.assert_array_equal(m.pooled_variant_inputs(tgt), m.pooled_inputs(tgt)[:, list(expected)])


def test_a_cached_encoder_names_the_device_that_pretrained_it(fit_split, tmp_path, monkeypatch):
    from safetensors.numpy import load_file, save_file
    from scorelm.methods.base import ENCODER_CACHE_ENV

    monkeypatch.setenv(ENCODER_CACHE_ENV, str(tmp_path / "cache"))
    m, _, _, _ = fit_tiny(fit_split, epochs=1)
    assert m.fitted_on == "cpu" and not m.encoder_from_cache
    (path,) = (tmp_path / "cache").glob("*.safetensors")
    tensors = load_file(str(path))
    save_file(tensors, str(path), metadata={"fit_device": "cuda:1"})          # as a GPU fit would have stored it
    again, _, _, _ = fit_tiny(fit_split, epochs=1)
    assert again.encoder_from_cache and again.fitted_on == "cuda:1"
    save_file(tensors, str(path))                                              # a cache from before devices were stored
    old, _, _, _ = fit_tiny(fit_split, epochs=1)
    assert old.encoder_from_cache and old.fitted_on is None


def test_a_damaged_encoder_cache_entry_is_named_with_what_to_do(fit_split, tmp_path, monkeypatch):
    from safetensors.numpy import load_file, save_file
    from scorelm.errors import DataError
    from scorelm.methods.base import ENCODER_CACHE_ENV

    monkeypatch.setenv(ENCODER_CACHE_ENV, str(tmp_path / "cache"))
    fit_tiny(fit_split, epochs=1)
    (path,) = (tmp_path / "cache").glob("*.safetensors")
    tensors = load_file(str(path))
    path.write_bytes(path.read_bytes()[:64])                                   # truncated
    with pytest.raises(DataError, match=f"{path.name}: a damaged encoder-cache entry.*delete it"):
        fit_tiny(fit_split, epochs=1)
    save_file({k: v for k, v in tensors.items() if k != "standardiser.scale"}, str(path))
    with pytest.raises(DataError, match="damaged encoder-cache entry.*standardiser.scale"):
        fit_tiny(fit_split, epochs=1)


def test_embed_gives_one_128_vector_per_frame(fit_split):
    m, tgt, tw, _ = fit_tiny(fit_split, epochs=1)
    z = m.embed(tgt)
    assert z.shape == (len(tgt), 128) and np.all(np.isfinite(z))
    np.testing.assert_allclose(m.window_scores(z, tw), m.scores(tgt, tw), atol=1e-6)


def test_scoring_before_fit_is_an_error(fit_split):
    _, tgt, tw, _ = fit_split()
    with pytest.raises(RuntimeError, match="fit"):
        registry.create("score", profile="ci").scores(tgt, tw)


def test_cached_encoders_memoise_embeddings_exactly_and_only_for_their_own_weights(fit_split, tmp_path, monkeypatch):
    from scorelm.methods.base import ENCODER_CACHE_ENV
    from scorelm.methods.score import method as score_method

    monkeypatch.setenv(ENCODER_CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(score_method, "_EMBED_MEMO", type(score_method._EMBED_MEMO)())
    calls = []
    real = ScoreMethod._embed_uncached

    def counting(self, x, mask):
        calls.append(x.shape[0])
        return real(self, x, mask)
    monkeypatch.setattr(ScoreMethod, "_embed_uncached", counting)
    a, tgt, tw, _ = fit_tiny(fit_split, seed=2)                  # pretrains and stores: keyed from here on
    sa = a.scores(tgt, tw)
    n_first = len(calls)
    b, _, _, _ = fit_tiny(fit_split, seed=2)                     # loads the cached encoder: every embedding hits
    assert len(calls) == n_first and np.array_equal(b.scores(tgt, tw), sa) and len(calls) == n_first
    monkeypatch.delenv(ENCODER_CACHE_ENV)
    c, _, _, _ = fit_tiny(fit_split, seed=2)                     # no cache folder: no key, so no memo
    assert len(calls) == n_first + 1
    b.encoder = c.encoder                                        # other weights behind the same object
    b.scores(tgt, tw)
    assert len(calls) == n_first + 2


def test_the_embedding_memo_stays_within_its_byte_bound(monkeypatch):
    from collections import OrderedDict

    from scorelm.methods.score import method as score_method

    monkeypatch.setattr(score_method, "_EMBED_MEMO", OrderedDict())
    monkeypatch.setattr(score_method, "EMBED_MEMO_BYTES", 3 * 4000)
    for i in range(5):
        score_method._memo_put(("w", str(i)), np.zeros(1000, np.float32))
    assert list(score_method._EMBED_MEMO) == [("w", "2"), ("w", "3"), ("w", "4")]


def test_an_interrupted_fit_resumes_its_pretraining_from_the_cache_folder(fit_split, tmp_path, monkeypatch):
    from scorelm.methods.base import ENCODER_CACHE_ENV

    cache = tmp_path / "cache"
    monkeypatch.setenv(ENCODER_CACHE_ENV, str(cache))
    whole, tgt, tw, _ = fit_tiny(fit_split, seed=1, epochs=3)
    for f in cache.iterdir():
        f.unlink()                                              # forget the finished encoder
    data, _, _, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=3, batch_frames=16)

    def stop_after_two(epoch, n_epochs, stats):
        if epoch == 2:
            raise KeyboardInterrupt
    m.progress = stop_after_two
    with pytest.raises(KeyboardInterrupt):
        m.fit(data, seed=1)
    assert [p.suffixes[-2:] for p in cache.iterdir()] == [[".resume", ".pt"]]
    data, _, _, _ = fit_split()
    resumed = registry.create("score", profile="ci", epochs=3, batch_frames=16)
    seen = []
    resumed.epoch_progress = lambda done, total: seen.append((done, total))
    resumed.fit(data, seed=1)
    assert resumed.resumed.epochs == 2 and not resumed.encoder_from_cache and seen == [(3, 3)]
    assert np.array_equal(resumed.scores(tgt, tw), whole.scores(tgt, tw))
    assert [p.suffix for p in cache.iterdir()] == [".safetensors"]


def test_a_fit_given_a_resume_file_keeps_its_pretraining_state_there_not_in_the_cache(fit_split, tmp_path,
                                                                                          monkeypatch):
    from scorelm.errors import DataError
    from scorelm.methods.base import ENCODER_CACHE_ENV
    from scorelm.methods.resume import ResumeFile

    cache = tmp_path / "cache"
    monkeypatch.setenv(ENCODER_CACHE_ENV, str(cache))
    whole, tgt, tw, _ = fit_tiny(fit_split, seed=1, epochs=3)
    for f in cache.iterdir():
        f.unlink()
    res = ResumeFile(tmp_path / "run" / "resume" / "job.pt", {"job": "score-fold"})

    def stop_after_two(epoch, n_epochs, stats):
        if epoch == 2:
            raise KeyboardInterrupt
    data, _, _, _ = fit_split()
    m = registry.create("score", profile="ci", epochs=3, batch_frames=16)
    m.resume, m.progress = res, stop_after_two
    with pytest.raises(KeyboardInterrupt):
        m.fit(data, seed=1)
    assert res.path.is_file() and not list(cache.iterdir())     # the caller's place; nothing beside the cache
    other = registry.create("score", profile="ci", epochs=3, batch_frames=16)
    other.resume = ResumeFile(res.path, {"job": "another-fold"})
    with pytest.raises(DataError, match="another fit"):
        other.fit(fit_split()[0], seed=1)                        # the caller's fingerprint is part of the state's
    resumed = registry.create("score", profile="ci", epochs=3, batch_frames=16)
    resumed.resume = res
    resumed.fit(fit_split()[0], seed=1)
    assert resumed.resumed.epochs == 2 and not res.path.exists()
    assert np.array_equal(resumed.scores(tgt, tw), whole.scores(tgt, tw))
    assert [p.suffix for p in cache.iterdir()] == [".safetensors"]
