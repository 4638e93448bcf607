"""flocking.tune: the objective, the trial's configuration, and one trial scored piece by piece on
the validation episodes (the Ray Tune driver itself needs the ``tune`` extra)."""

from __future__ import annotations

import importlib.util
import math

import pytest

from flocking.evaluation import VALIDATION_SEED, Evaluation
from flocking.tune import SPACE, Param, main, run_trial, score, trial_config


def test_the_score_weighs_success_most_and_penalises_tracking():
    def cell(success, cohesion, order, tracking):
        return Evaluation("x", 5, 10, 4, 50, success, 0, order, 0, tracking, 0, 1, cohesion, 0)

    good = cell(1.0, 1.0, 0.9, 0.4)
    assert score([good]) == pytest.approx(4 + 1 + 0.9 - 0.2)
    assert score([good, cell(0.5, 1.0, 0.9, 0.4)]) == pytest.approx((5.7 + 3.7) / 2)
    assert score([cell(1.0, 1.0, math.nan, 0.4)]) == pytest.approx(4.8)  # no neighbourhood: 0
    with pytest.raises(ValueError, match="at least one"):
        score([])


def test_trial_configs_are_residual_runs_with_the_searched_settings():
    cfg = trial_config({"c_k": 0.5, "ent_coef": 0.0, "init_std": 0.1, "residual_bound": 0.5}, 1e6)
    assert cfg.base == "reynolds" and cfg.policy == "mlp" and cfg.scheme == "gibbs"
    assert cfg.gibbs == {"c_k": 0.5} and cfg.ppo == {"ent_coef": 0.0}
    assert cfg.init_std == 0.1 and cfg.residual_bound == 0.5 and cfg.agent_steps == 10**6
    with pytest.raises(ValueError, match="unknown parameters"):
        trial_config({"gamma": 0.9}, 1e6)
    with pytest.raises(ValueError, match="low < high"):
        Param(1.0, 0.5)
    assert set(SPACE) >= {"ent_coef", "init_std", "c_k"}


def test_a_trial_trains_in_pieces_and_is_scored_on_validation_episodes(tmp_path, monkeypatch):
    from flocking import tune

    seeds = []
    real = tune.rollout

    def spy(actor, config, episodes, **kw):
        seeds.append(kw["seed"])
        return real(actor, config, episodes, **kw)

    monkeypatch.setattr(tune, "rollout", spy)
    reports = []
    small = dict(
        mix=((3, 2),),
        n_envs=2,
        episode_length=20,
        hidden=(8,),
        ppo=dict(n_steps=10, n_minibatches=2, update_epochs=1),
    )
    last = run_trial(
        {"c_k": 0.5, "init_std": 0.2},
        tmp_path / "t",
        budget=3 * 2 * 20 * 3,  # three rounds of episodes
        chunks=3,
        episodes=2,
        steps=10,
        report=reports.append,
        configurations=((3, 2),),
        **small,
    )
    assert [r["iterations"] for r in reports] == [2.0, 4.0, 6.0]
    assert last == reports[-1] and set(seeds) == {VALIDATION_SEED}
    assert {"score", "success_3x2", "cohesion_3x2", "order_3x2", "tracking_3x2"} <= set(last)
    assert (tmp_path / "t" / "policy.pt").exists()


@pytest.mark.skipif(
    importlib.util.find_spec("optuna") is not None, reason="the tune extra is installed"
)
def test_without_the_tune_extra_the_cli_says_how_to_install_it(capsys):
    assert main(["--trials", "1"]) == 2
    assert "make tune" in capsys.readouterr().err


def test_the_cli_refuses_bad_arguments_before_any_work():
    with pytest.raises(SystemExit):
        main(["--trials", "0"])
    with pytest.raises(SystemExit):
        main(["--budget", "nan"])
