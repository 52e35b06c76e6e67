"""Set-up shared by several test modules (the test directory is on ``sys.path`` under pytest):
small network sizes, the two-robot chain family, the tiny training run, the CLI runner.
Sample robots built from the model live in :mod:`robots.samples`."""

from __future__ import annotations

from casnet_warp import cli

#: CASNET policy, value and Q networks small enough for learning tests of seconds.
SMALL_NETS = {
    "policy": dict(encoder_hidden=16, meta_hidden=(32,), decoder_hidden=16),
    "value": dict(encoder_hidden=16, head_hidden=(32,)),
    "q": dict(encoder_hidden=16, head_hidden=(32,)),
}
#: Two chains of the toy reacher (link lengths): one link and two.
FAM2 = {"chain1": [0.9], "chain2": [0.5, 0.4]}

#: TrainConfig fields of a tiny PPO run on the five training reachers: 5 robots x 2 worlds x
#: 20 steps = 200 env steps per PPO iteration; episodes of 20 steps; two iterations.
TINY_TRAIN = dict(
    worlds_per_robot=2,
    task={"max_steps": 20},
    hparams={"n_steps": 20},
    backend="mujoco",
    total_steps=400,
    eval_episodes=2,
    log_formats=("csv",),
)


def cli_run(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``casnet-warp ARGV...`` in-process: exit code, stdout, stderr."""
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err
