"""The nearest-centroid sanity floor: nearest source class centre of the window's mean standardised raw token."""
import numpy as np

from scorelm.methods import registry

from .methods_synth import LAYOUT, make_fitdata, make_token_frameset


def test_scores_are_negative_squared_distances_to_the_source_class_centres_of_pooled_tokens():
    frames = make_token_frameset()
    source = frames.subset(np.flatnonzero(frames.recording != "vibration2"))
    target = frames.subset(np.flatnonzero(frames.recording == "vibration2"))
    data = make_fitdata(source)
    m = registry.create("centroid").fit(data, seed=0)

    def pooled(fs):                                   # valid peaks only: the padded third peak never counts
        return np.array([fs.tokens[f][fs.mask[f]].astype(np.float64).mean(axis=0) for f in range(len(fs))])

    p = pooled(source)[np.flatnonzero(source.quality)]
    mean, std = p.mean(axis=0), p.std(axis=0) + 1e-6
    z = lambda fs, wins: np.array([((pooled(fs)[w] - mean) / std).mean(axis=0) for w in wins])   # noqa: E731
    centres = np.array([z(source, data.windows)[data.window_labels == c].mean(axis=0) for c in range(5)])
    wins = make_fitdata(target).windows
    expected = -((z(target, wins)[:, None] - centres[None]) ** 2).sum(axis=-1)
    np.testing.assert_allclose(m.scores(target, wins), expected, rtol=1e-4)
    assert m.classes == (0, 1, 2, 3, 4)              # native five-class output: Healthy is a column too
    np.testing.assert_array_equal(m.predict(target, wins), np.argmax(expected, axis=1))


def test_it_counts_five_centres_before_and_after_fitting():
    m = registry.create("centroid")
    assert m.n_inference_params() == 5 * LAYOUT.token_width == 2830
    frames = make_token_frameset()
    assert m.fit(make_fitdata(frames), seed=0).n_inference_params() == 2830
