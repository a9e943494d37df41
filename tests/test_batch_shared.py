"""The batch's shared threshold: one level learned on the before fields, applied to all.

Fields are drawn by ``tests/_truth_fields.py`` (no katimage code) with one set of optics.
"""

from __future__ import annotations

import numpy as np
import pytest

from katimage.batch.shared import learn_threshold
from katimage.imageio import write_tiff
from katimage.segment import Pipeline, default_pipeline

from _truth_fields import match_truth, render_field

OPTICS = dict(polarity="dark", contrast=0.5, halo="bright", limb=0.1, psf_sigma_px=1.2, gradient=0.0,
              vignetting=0.0, d_median_px=12.0, bits=12)


@pytest.fixture(scope="module")
def fields(tmp_path_factory):
    d = tmp_path_factory.mktemp("fields")
    before = []
    for seed in range(3):
        f = render_field((384, 384), coverage=0.2, seed=seed, **OPTICS)
        write_tiff(d / f"before_{seed}.tif", f.image, 1.0)
        before.append(str(d / f"before_{seed}.tif"))
    sparse = render_field((384, 384), n_particles=4, seed=11, **OPTICS)  # < 1 % coverage
    return before, sparse


def test_learned_level_is_shared_and_keeps_sparse_fields_clean(fields):
    before, sparse = fields
    pipe, learned = learn_threshold(default_pipeline(), [(p, 1.0) for p in before])
    assert learned["n_fields"] == 3 and learned["polarity"] == "dark"
    assert pipe.threshold.level_grey == learned["level_grey"] and pipe.threshold.polarity == "dark"
    lv = np.array(learned["levels"])
    assert np.ptp(lv) < 0.1 * np.median(lv)  # same optics, nearly the same level
    assert Pipeline.loads(pipe.dumps()) == pipe  # the learned level is in the recorded pipeline
    r = pipe.run(sparse.image, 1.0)
    assert r.info["threshold_source"] == "given" and r.threshold == learned["level_grey"]
    t = r.table
    m = match_truth(sparse.truth, t["y_um"] - 0.5, t["x_um"] - 0.5, t["d_um"], edge=t["edge"], resolved=t["resolved"])
    assert len(m.false_index) == 0 and len(m.missed_index) <= 1


def test_not_learned_when_told_otherwise(fields):
    before, _ = fields
    files = [(p, 1.0) for p in before]
    otsu = Pipeline.from_dict({"stages": [{"use": "otsu"}, {"use": "label"}, {"use": "measure"}]})
    assert learn_threshold(otsu, files) == (otsu, None)
    d = default_pipeline().to_dict()
    d["stages"][2]["level_grey"] = 1234.0
    fixed = Pipeline.from_dict(d)
    assert learn_threshold(fixed, files) == (fixed, None)
    assert learn_threshold(default_pipeline(), [("/nonexistent/x.tif", 1.0)])[1] is None


def test_kat_toml_switch(tmp_path):
    from katimage.batch.experiment import load_experiment
    from katimage.errors import ConfigError

    (tmp_path / "before").mkdir()
    (tmp_path / "after").mkdir()
    img = np.zeros((16, 16), np.uint8)
    write_tiff(tmp_path / "before" / "a.tif", img, 1.0)
    write_tiff(tmp_path / "after" / "a.tif", img, 1.0)
    base = ('[particle]\nmaterial = "316L"\n[substrate]\nmaterial = "UPVC"\n[calibration]\npx_um = 1.0\n'
            '[before]\nimages = "before"\n[[impact]]\nname = "A"\nvelocity_m_s = 1.4\nimages = "after"\n')
    (tmp_path / "kat.toml").write_text(base)
    assert load_experiment(tmp_path).shared_threshold is True
    (tmp_path / "kat.toml").write_text(base + "[pipeline]\nshared_threshold = false\n")
    exp = load_experiment(tmp_path)
    assert exp.shared_threshold is False and exp.pipeline is None
    assert exp.effective_config()["pipeline"]["shared_threshold"] is False
    (tmp_path / "kat.toml").write_text(base + "[pipeline]\nshared_threshold = 1\n")
    with pytest.raises(ConfigError, match="shared_threshold"):
        load_experiment(tmp_path)
