"""The new-DOF retraining recipes (experiments.jobs): ours and the authors' ``train_6`` mode,
setting by setting, against the values read off the authors' trainer by hand."""

from __future__ import annotations

import pytest
import torch
from support import TINY_TRAIN

from experiments import jobs as J


def test_authors_recipe_by_hand():
    # their train_6: one env, 300 steps per iteration, minibatches of 4 steps -> 75 per
    # iteration, one epoch, lr 3e-4, Adam eps 1e-8 anew each iteration, no gradient clipping,
    # the value loss clipped at 0.2, no normaliser (frozen: the nearest with ours)
    rs = J.retrain_settings("authors", worlds=8, n_steps=300)
    assert rs["worlds"] == 1 and rs["fresh_adam"] and rs["freeze_normalizer"]
    assert rs["hparams"] == {"n_epochs": 1, "n_minibatches": 75, "lr": 3e-4,
                             "max_grad_norm": 1e6, "clip_range_vf": 0.2, "adam_eps": 1e-8}
    assert J.retrain_settings("ours", 8, 300) == {"hparams": {}, "worlds": 8,
                                                  "fresh_adam": False,
                                                  "freeze_normalizer": False}
    # one setting alone keeps ours otherwise: 8 worlds x 300 steps / 4 = 600 minibatches
    one = J.retrain_settings(["minibatch_4_one_epoch"], 8, 300)
    assert one["worlds"] == 8 and one["hparams"] == {"n_epochs": 1, "n_minibatches": 600}
    with pytest.raises(ValueError, match="retraining recipe 'theirs'"):
        J.retrain_settings("theirs", 8, 300)
    with pytest.raises(ValueError, match="lr_1e-4"):
        J.retrain_settings(["lr_1e-4"], 8, 300)


def test_frozen_normalizer_and_fresh_adam(tmp_path):
    from casnet_warp.api import load_algorithm, train
    from casnet_warp.config import TrainConfig

    J.worker_init(1)
    base = train(TrainConfig(family="reacher", algo="ppo", policy="casnet", seed=1,
                             out=str(tmp_path / "base"), **{**TINY_TRAIN, "total_steps": 200,
                                                            "eval_episodes": 1,
                                                            "eval_splits": ()}))
    norm0 = load_algorithm(base).normalizer.state()
    runs = {}
    for name, recipe in (("ours", "ours"), ("theirs", ["frozen_normalizer", "fresh_adam"])):
        # 2 iterations of 20 steps of one world on the 6-DOF reacher
        run = J.retrain_run(base, tmp_path / name, ["Reacher-v60"], 40, 1, recipe)
        runs[name] = load_algorithm(run)
    frozen = runs["theirs"].normalizer.state()
    moved = runs["ours"].normalizer.state()
    assert all(torch.equal(frozen[k], norm0[k]) for k in norm0)
    assert any(not torch.equal(moved[k], norm0[k]) for k in norm0)
    # ours keeps one Adam (its moments survive the iterations); theirs starts a new one after
    # every iteration, so the saved one has no state yet
    assert len(runs["ours"].optimizer.state) > 0
    assert len(runs["theirs"].optimizer.state) == 0
    assert runs["theirs"].num_steps == runs["ours"].num_steps == 40
