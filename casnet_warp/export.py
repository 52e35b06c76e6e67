"""Export a trained CASNET policy to ONNX, specialised to one robot, for controllers outside
Python.

    >>> import casnet_warp
    >>> casnet_warp.export_onnx("runs/casnet", "Reacher-v21", "policy.onnx")
    PosixPath('policy.onnx')       # and policy.onnx.json, the sidecar

What the graph computes: the run's deterministic action for raw observations of that robot,
exactly as ``Algorithm.predict(obs, deterministic=True)`` does: the observation normaliser
(inside the graph: feed raw features), the CASNET encoders, meta-policy and decoders, then the
algorithm's squashing (PPO clips the Gaussian mean to [-1, 1]; SAC, DDPG+HER, SHAC and APG take
``tanh`` of it).

Specialised to one robot, the cascade has fixed sequence lengths (the robot's limbs and links
per limb), so each recurrent pass is a plain ONNX ``GRU``/``LSTM`` over exactly the real links:
no packed sequences, no padding inside a cell. The batch dimension ``N`` is free.

Inputs (float32; an input whose feature width is 0 for the family is left out):

- ``link`` (N, L, K, F_link): per-link features, limb by limb, links base to tip; a limb with
  fewer than K links leaves its last rows unused (any value);
- ``limb`` (N, L, F_limb): per-limb features (crawlers);
- ``external`` (N, F_ext): goal, fingertip, torso state, as the family's feature set says.

Output ``action`` (N, nu): one value per actuator in ``Robot.links`` order, in [-1, 1]; the
simulator clamps it to each actuator's ``ctrlrange`` and applies ``gear * ctrl`` as torque.

The JSON sidecar (``<file>.json``) gives all of that for a controller: the inputs with their
shapes and the feature columns (``docs/observations.md`` defines each feature, unit and
frame), the links and actuators in order, the normaliser's statistics (informational: the
graph applies them), the squashing, and each actuator's ``ctrlrange`` and gear, and the control
period.

Only CASNET policies are exported (the MLP baselines need the whole family's padded flat
layout and are not a deployment target here); the ``--robot`` must fit the run's family.

Checks before anything is reported written: every policy weight and normaliser statistic is
finite and every variance >= 0 (a NaN weight makes torch predict NaN while an ONNX runtime may
return finite actions a controller would act on); the written graph, run by onnxruntime (or
ONNX's reference evaluator without it), gives the torch module's actions within
:data:`CHECK_TOLERANCE` on :data:`CHECK_SAMPLES` seeded random observations; the sidecar is
strict JSON. The graph is written to a temporary file beside the target and renamed into
place only then (:func:`casnet_warp.safeio.output_file`); a target that is a symbolic link,
device, FIFO or directory is refused before any work.
"""

from __future__ import annotations

import copy
import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch

from casnet_warp.algos.normalize import CascadeNormalizer, IdentityNormalizer
from casnet_warp.api import load_algorithm, load_run_config, resolve_robots
from casnet_warp.config import ALGORITHMS
from casnet_warp.rundir import check_config_family
from casnet_warp.safeio import atomic_write, check_output_target, output_file
from kinematics.features import EXTERNAL_FEATURES, LIMB_FEATURES, LINK_FEATURES, ObsBuilder
from robots import registry
from robots.model import Robot

# onnx is optional (the onnx extra): imported where an export starts, to fail with the hint.

__all__ = ["export_onnx", "CHECK_SAMPLES", "CHECK_TOLERANCE", "ExportCheckError",
           "SIDECAR_FORMAT", "SIDECAR_VERSION", "SQUASH", "sidecar_path"]

SIDECAR_FORMAT = "casnet-warp-onnx-policy"
SIDECAR_VERSION = 1
#: How each algorithm turns the policy network's mean into its deterministic action.
SQUASH = {name: a.squash for name, a in ALGORITHMS.items()}
#: Opset of the exported graph (GRU/LSTM, Gather, Concat, Tanh, Clip; onnxruntime >= 1.14).
OPSET = 17
#: Observations on which the written graph must reproduce the torch module's actions.
CHECK_SAMPLES = 64
#: Largest |ONNX - torch| accepted on them (float32 graphs agree to ~1e-6 on actions in
#: [-1, 1]; tests/test_export.py measures 1e-5 on real rollouts).
CHECK_TOLERANCE = 1e-4


class ExportCheckError(ValueError):
    """The policy cannot be exported faithfully: non-finite weights or statistics, or the
    written graph disagrees with torch."""


def _check_finite(run: Path, algo, actor) -> None:
    """Refuse a policy whose weights or normaliser hold NaN/inf or a negative variance."""
    bad = []
    for name, t in actor.state_dict().items():
        if torch.is_floating_point(t) and not bool(torch.isfinite(t).all()):
            bad.append(f"policy weight {name!r}")
    norm = algo.normalizer
    if isinstance(norm, CascadeNormalizer):
        for part in ("link", "limb", "external"):
            rms = getattr(norm, part)
            for stat in ("mean", "var"):
                t = getattr(rms, stat).detach()
                if t.numel() and not bool(torch.isfinite(t).all()):
                    bad.append(f"normaliser {part}.{stat}")
            if rms.var.numel() and bool((rms.var < 0).any()):
                bad.append(f"normaliser {part}.var (negative)")
        for stat in ("eps", "clip"):
            v = float(getattr(norm, stat))
            if not (v > 0 and v < float("inf")):
                bad.append(f"normaliser {stat} = {v}")
    if bad:
        raise ExportCheckError(
            f"{run}: cannot export a policy that is not finite: {', '.join(bad[:6])}"
            + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
            + " hold NaN or inf values (a diverged or damaged run); torch predicts NaN for it")


def _sample_inputs(example: dict, n: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {k: torch.randn((n, *v.shape[1:]), generator=g) for k, v in example.items()}


def _run_onnx(path: Path, feeds: dict) -> Any:
    """The graph's ``action`` output on ``feeds`` (name -> float32 array)."""
    try:
        import onnxruntime as ort

        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        return sess.run(["action"], feeds)[0]
    except ImportError:
        from onnx.reference import ReferenceEvaluator

        return ReferenceEvaluator(str(path)).run(["action"], feeds)[0]


def _check_graph(path: Path, module, example: dict) -> float:
    """Largest |ONNX - torch| of the written graph on seeded random inputs; refuses a graph
    that disagrees or gives non-finite actions."""
    import numpy as np

    xs = _sample_inputs(example, CHECK_SAMPLES)
    with torch.no_grad():
        want = module(*xs.values()).double().numpy()
    got = np.asarray(_run_onnx(path, {k: v.numpy() for k, v in xs.items()}), dtype=np.float64)
    if got.shape != want.shape:
        raise ExportCheckError(f"the written graph's actions have shape {got.shape}, torch's "
                               f"{want.shape}: export refused")
    if not (np.isfinite(want).all() and np.isfinite(got).all()):
        raise ExportCheckError("the policy gives non-finite actions on sample observations: "
                               "export refused")
    err = float(np.max(np.abs(got - want))) if got.size else 0.0
    if err > CHECK_TOLERANCE:
        raise ExportCheckError(f"the written graph differs from torch by {err:.3g} (more than "
                               f"{CHECK_TOLERANCE:g}) on sample observations: export refused")
    return err


def sidecar_path(onnx_path: str | os.PathLike) -> Path:
    """Where the sidecar of ``onnx_path`` goes: ``policy.onnx`` -> ``policy.onnx.json``."""
    p = Path(onnx_path)
    return p.with_name(p.name + ".json")


def _resolve_robot(item: Any, cfg) -> Any:
    """The Robot of ``item`` (a registered name, an MJCF/URDF path or a Robot), checked to belong
    to the run's family (a user's file without family metadata is ``"custom"`` and allowed)."""
    if isinstance(item, str) and item in registry.SPLITS:
        raise ValueError(f"give one robot to export, not the split {item!r}")
    (robot, _), = resolve_robots([item], cfg)
    if not isinstance(robot, Robot):  # pragma: no cover - resolve_robots returns Robots
        raise ValueError(f"cannot export for {item!r}")
    if robot.family not in (cfg.family, "custom"):
        raise ValueError(f"robot {robot.name!r} is a {robot.family}; this run was trained on the "
                         f"{cfg.family} family")
    return robot


def _static_policy(algo, robot, builder):
    """A torch module computing ``algo``'s deterministic action for ``robot`` without packed
    sequences (module docstring); returns (module, example inputs, input names)."""
    import torch.nn as nn


    actor = copy.deepcopy(getattr(algo, algo.actor_name)).float().eval()
    if getattr(actor, "arch", None) != "casnet":
        raise ValueError(
            f"only CASNET policies can be exported; this run's policy is "
            f"{getattr(actor, 'arch', type(actor).__name__)!r} (an MLP baseline)")
    squash = SQUASH.get(algo.algo_name)
    if squash is None:
        raise ValueError(f"no deterministic action rule for algorithm {algo.algo_name!r}")
    norm = algo.normalizer
    if not isinstance(norm, (CascadeNormalizer, IdentityNormalizer)):
        raise ValueError(f"unknown observation normaliser {type(norm).__name__}")
    n_links = [lb.dof for lb in robot.limbs]
    L, K = builder.max_limbs, builder.max_links
    depth = actor.spec.depth
    F, FL, FE = builder.link_dim, builder.limb_dim, builder.ext_dim

    def stats(rms):
        mean = rms.mean.detach().to("cpu", torch.float32)
        std = torch.sqrt(rms.var.detach().to("cpu", torch.float64) + norm.eps).float()
        return mean, std

    class Static(nn.Module):
        def __init__(self):
            super().__init__()
            self.actor = actor
            self.normalise = isinstance(norm, CascadeNormalizer)
            if self.normalise:
                self.clip = float(norm.clip)
                for name in ("link", "limb", "external"):
                    m, s = stats(getattr(norm, name))
                    self.register_buffer(f"{name}_mean", m)
                    self.register_buffer(f"{name}_std", s)

        def _norm(self, x, name):
            if not self.normalise:
                return x
            m, s = getattr(self, f"{name}_mean"), getattr(self, f"{name}_std")
            return ((x - m) / s).clamp(-self.clip, self.clip)

        @staticmethod
        def _rnn(rnn, x):
            """Full-length pass: per-step outputs (N, T, D*H) and the top layer's final hidden
            state, directions concatenated (N, D*H), as ``run_packed`` returns them."""
            out, hn = rnn(x)
            if isinstance(hn, tuple):
                hn = hn[0]
            D = 2 if rnn.bidirectional else 1
            return out, torch.cat([hn[-D + d] for d in range(D)], dim=-1)

        def forward(self, *xs):
            inp = dict(zip(self.names, xs, strict=True))
            link, limb, external = inp["link"], inp.get("limb"), inp.get("external")
            a = self.actor
            enc = a.encoder
            N = link.shape[0]
            seqs, lasts = [], []
            for li, n in enumerate(n_links):
                x = self._norm(link[:, li, :n], "link")
                s, h = self._rnn(enc.link_rnn, x)
                seqs.append(s)
                lasts.append(h)
            limb_code = torch.stack(lasts, dim=1)  # (N, L, H1)
            parts_ext = [] if external is None else [self._norm(external, "external")]
            if depth == 2:
                limb_in = limb_code if limb is None else torch.cat(
                    [limb_code, self._norm(limb, "limb")], dim=-1)
                limb_hidden, robot_rep = self._rnn(enc.limb_rnn, limb_in)
                summary = torch.cat([robot_rep, *parts_ext], dim=-1)
            else:
                parts = [limb_code[:, 0]]
                if limb is not None:
                    parts.append(self._norm(limb[:, 0], "limb"))
                summary = torch.cat(parts + parts_ext, dim=-1)
            meta = a.meta_policy(summary)
            if depth == 2:
                dec_in = torch.cat([meta[:, None].expand(N, L, meta.shape[-1]), limb_hidden], -1)
                upper, _ = self._rnn(a.limb_decoder, dec_in)
            else:
                upper = meta[:, None].expand(N, L, meta.shape[-1])
            means = []
            for li, n in enumerate(n_links):
                u = upper[:, li, None].expand(N, n, upper.shape[-1])
                d, _ = self._rnn(a.link_decoder, torch.cat([u, seqs[li]], dim=-1))
                means.append(a.action_head(d)[..., 0])  # (N, n)
            mean = torch.cat(means, dim=1)  # Robot.links order: limb by limb, base to tip
            return mean.clamp(-1.0, 1.0) if squash == "clip" else torch.tanh(mean)

    ex = {"link": torch.zeros(2, L, K, F)}
    if FL:
        ex["limb"] = torch.zeros(2, L, FL)
    if FE:
        ex["external"] = torch.zeros(2, FE)
    module = Static().eval()
    module.names = list(ex)
    return module, ex, squash


def _feature_columns(names, widths: dict, goal_dim: int) -> list[dict]:
    out, c = [], 0
    for n in names:
        w = widths[n] if widths[n] >= 0 else goal_dim
        out.append({"name": n, "columns": list(range(c, c + w))})
        c += w
    return out


def _sidecar(run: Path, cfg, algo, robot, builder, squash: str, onnx_name: str,
             inputs: list[str]) -> dict:
    fs = builder.features
    L, K = builder.max_limbs, builder.max_links
    shapes = {"link": ["N", L, K, builder.link_dim], "limb": ["N", L, builder.limb_dim],
              "external": ["N", builder.ext_dim]}
    feats = {"link": _feature_columns(fs.link, LINK_FEATURES, builder.goal_dim),
             "limb": _feature_columns(fs.limb, LIMB_FEATURES, builder.goal_dim),
             "external": _feature_columns(fs.external, EXTERNAL_FEATURES, builder.goal_dim)}
    norm: dict[str, Any] = {"applied_in_graph": True,
                            "formula": "clip((x - mean) / sqrt(var + eps), -clip, clip)"}

    if isinstance(algo.normalizer, CascadeNormalizer):
        norm.update(clip=float(algo.normalizer.clip), eps=float(algo.normalizer.eps))
        for name in inputs:
            rms = getattr(algo.normalizer, name)
            norm[name] = {"mean": [float(v) for v in rms.mean.double().cpu()],
                          "var": [float(v) for v in rms.var.double().cpu()]}
    else:
        norm = {"applied_in_graph": False, "note": "the run trained without normalisation"}
    actuators = []
    for lb in robot.limbs:
        for lk in lb.links:
            act = lk.actuator
            actuators.append({"limb": lb.name, "link": lk.name, "joint": lk.joint_name,
                              "actuator": f"{lk.name}_motor", "ctrlrange": list(act.ctrlrange),
                              "gear": float(act.gear)})
    return {
        "format": SIDECAR_FORMAT,
        "version": SIDECAR_VERSION,
        "onnx": onnx_name,
        "opset": OPSET,
        "run": str(run),
        "method": cfg.method,
        "algo": cfg.algo,
        "family": cfg.family,
        "features": cfg.features,
        "robot": robot.name,
        "robot_family": robot.family,
        "dof": robot.dof,
        "control_period_s": float(robot.options.timestep * robot.options.frame_skip),
        "inputs": [{"name": n, "dtype": "float32", "shape": shapes[n], "features": feats[n]}
                   for n in inputs],
        "limbs": [{"name": lb.name, "links": [lk.name for lk in lb.links], "n_links": lb.dof}
                  for lb in robot.limbs],
        "padding": "link rows k >= n_links of a limb are not read (any value)",
        "normalizer": norm,
        "outputs": [{"name": "action", "dtype": "float32", "shape": ["N", robot.nu]}],
        "action": {"range": [-1.0, 1.0], "squash": squash,
                   "squash_rule": "clip(mean, -1, 1)" if squash == "clip" else "tanh(mean)",
                   "to_torque": "torque = gear * clamp(action, ctrlrange)",
                   "actuators": actuators},
        "observations_doc": "docs/observations.md",
    }


def export_onnx(
    run_dir: str | os.PathLike,
    robot: Any,
    path: str | os.PathLike = "policy.onnx",
    *,
    overwrite: bool = True,
) -> Path:
    """Export the run's deterministic policy for ``robot`` to ONNX (module docstring).

    Args:
        run_dir: a run directory written by ``casnet_warp.train`` (a CASNET policy).
        robot: a registered robot name, a path to an MJCF/URDF file, or a Robot of the run's
            family.
        path: the ``.onnx`` file to write; the sidecar goes to ``<path>.json``.
        overwrite: replace existing files (else FileExistsError).

    Returns:
        The path of the ONNX file.

    Raises:
        ValueError: the robot does not fit the run's family or its trained network, the policy
            is not CASNET, or the path does not end in ``.onnx``.
        FileNotFoundError: no such run or robot file.
        ImportError: ``onnx`` is not installed (``pip install -e ".[onnx]"``).
    """
    out = Path(path)
    if out.suffix.lower() != ".onnx":
        raise ValueError(f"the output file must end in .onnx, got {out}")
    side = sidecar_path(out)
    check_output_target(out, "ONNX file")  # before any work: a link, FIFO, device, folder
    check_output_target(side, "ONNX sidecar")
    if not overwrite:
        for p in (out, side):
            if p.exists():
                raise FileExistsError(f"{p} exists (pass overwrite=True to replace it)")
    try:
        import onnx  # noqa: F401 - torch.onnx needs it; fail early with the install hint
    except ImportError as exc:
        raise ImportError('ONNX export needs the onnx package: pip install -e ".[onnx]"') from exc
    run = Path(run_dir)
    cfg = load_run_config(run)
    check_config_family(cfg.family, cfg.robots, run)
    if cfg.policy != "casnet":
        raise ValueError(f"only CASNET policies can be exported; this run is {cfg.method} "
                         f"({cfg.policy!r})")
    algo = load_algorithm(run)
    rob = _resolve_robot(robot, cfg)
    # The family's observation rules (limb order, one actuator per link, depth) for this robot.
    builder = ObsBuilder([rob], [0], cfg.features, family=cfg.family)
    spec = algo.spec
    got = (builder.link_dim, builder.limb_dim, builder.ext_dim, builder.features.depth)
    want = (spec.link_dim, spec.limb_dim, spec.ext_dim, spec.depth)
    if got != want:
        raise ValueError(f"robot {rob.name!r} gives observations (F_link, F_limb, F_ext, depth) "
                         f"= {got}; the run's network was built for {want}")
    module, example, squash = _static_policy(algo, rob, builder)
    _check_finite(run, algo, module.actor)
    names = list(example)
    dyn = {n: {0: "N"} for n in names} | {"action": {0: "N"}}
    doc = _sidecar(run, cfg, algo, rob, builder, squash, out.name, names)
    sidecar = (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode()
    with output_file(out, "ONNX file") as tmp:
        with torch.no_grad(), warnings.catch_warnings():
            # The TorchScript-based exporter maps nn.GRU/nn.LSTM to the ONNX GRU/LSTM ops. Its
            # deprecation notice and tracer warnings (Python-constant shapes: this graph is
            # specialised to one robot on purpose) are not the user's concern.
            warnings.simplefilter("ignore")
            torch.onnx.export(module, tuple(example.values()), str(tmp), input_names=names,
                              output_names=["action"], dynamic_axes=dyn, opset_version=OPSET,
                              dynamo=False)
        _check_graph(tmp, module, example)
    atomic_write(side, sidecar, "ONNX sidecar")
    return out
