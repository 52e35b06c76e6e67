"""Seeded fuzzing of what a user hands casnet-warp (issue 14): robot files of the paper's
families written by our writers, then mutated byte by byte and element by element, and run
directories with mutated config, manifest and checkpoint files.

The promise checked: every case ends, within a time bound, in either a result (a Robot; a
loaded run) or the project's own error, a ValueError naming the file (robot files: a
``RobotFileError`` whose message starts with the file and names the element or line). Never a
traceback of another type, never a hang. A robot that parses must also compile in MuJoCo
(``to_mjcf`` then ``mujoco.MjModel``), the independent check that the reader accepted
nothing the physics cannot hold.
"""

from __future__ import annotations

import copy
import json
import random
import shutil
import time
from pathlib import Path

import mujoco
import pytest
from lxml import etree

from robots import registry
from robots.io import load_robot, robot_to_string
from robots.mjcf import to_mjcf
from robots.xmlsafe import RobotFileError

SEED = 14
#: Cases per robot format; x2 formats. Each case is one file read (+ one MuJoCo compile).
CASES_PER_FORMAT = 160
#: Seconds one robot file may take to read (the readers bound size, nesting and count).
FILE_BOUND_S = 5.0
SOURCES = ["Reacher-v21", "Reacher-v52", "Manipulator-v7-03", "Quadruped-v10", "Hexapod-v26"]

JUNK_VALUES = ["nan", "inf", "-inf", "1e309", "-1", "0", "", "abc", "1e300", "-1e300",
               "1e-300", "1 2", "1 2 3 4 5 6 7 8 9 10", "0x10", "  ", "1e9", "-0"]


def _mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    kind = rng.randrange(8)
    n = len(data)
    i, j = sorted(rng.randrange(n) for _ in range(2))
    if kind == 0:  # flip bytes
        b = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            k = rng.randrange(n)
            b[k] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == 1:  # delete a range
        return data[:i] + data[j:]
    if kind == 2:  # duplicate a range
        return data[:j] + data[i:j] + data[j:]
    if kind == 3:  # truncate
        return data[:i]
    if kind == 4:  # insert random bytes
        return data[:i] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 16))) + data[i:]
    if kind == 5:  # insert XML trouble
        bits = [b"<!ENTITY x 'y'>", b"&x;", b"\x00", b"<![CDATA[", b"]]>", b"<?pi x?>",
                b"<!DOCTYPE r [<!ENTITY a 'b'>]>", b"&#0;", b"\xef\xbb\xbf", b"<a><a><a>"]
        return data[:i] + rng.choice(bits) + data[i:]
    if kind == 6:  # another encoding, with or without a declaration that says so
        text = data.decode("utf-8", "replace")
        if rng.random() < 0.5:
            text = text.replace("<!--", "<!DOCTYPE x [<!ENTITY e 'v'>]><!--", 1)
        return text.encode(rng.choice(["utf-16", "utf-32", "utf-16-le"]))
    return data[:i] + data[j:i:-1] + data[j:]  # reverse a range


def _mutate_tree(data: bytes, rng: random.Random) -> bytes:
    root = etree.fromstring(data)
    els = [e for e in root.iter() if isinstance(e.tag, str)]
    el = rng.choice(els)
    kind = rng.randrange(7)
    if kind == 0 and el is not root:  # delete an element
        el.getparent().remove(el)
    elif kind == 1 and el is not root:  # duplicate an element (names collide)
        el.addnext(copy.deepcopy(el))
    elif kind == 2 and el.attrib:  # junk attribute value
        k = rng.choice(list(el.attrib))
        el.set(k, rng.choice(JUNK_VALUES))
    elif kind == 3 and el.attrib:  # drop an attribute
        del el.attrib[rng.choice(list(el.attrib))]
    elif kind == 4 and el is not root:  # move an element under another one
        other = rng.choice(els)
        if el not in other.iterancestors() and other is not el:
            el.getparent().remove(el)
            other.append(el)
    elif kind == 5:  # rename a tag
        el.tag = rng.choice(["body", "joint", "link", "geom", "site", "foo", "include", "frame"])
    else:  # deep nesting
        cur = el
        for _ in range(rng.choice([10, 300, 2000])):
            cur = etree.SubElement(cur, el.tag if isinstance(el.tag, str) else "body")
    return etree.tostring(root)


def _cases(fmt: str) -> list[tuple[str, bytes]]:
    rng = random.Random(f"{SEED}-{fmt}")
    texts = [robot_to_string(registry.get(n), fmt).encode() for n in SOURCES]
    out = []
    for k in range(CASES_PER_FORMAT):
        data = texts[k % len(texts)]
        for _ in range(rng.choice([1, 1, 2, 3])):
            try:
                data = (_mutate_tree if rng.random() < 0.5 else _mutate_bytes)(data, rng)
            except (etree.XMLSyntaxError, ValueError, IndexError):
                data = _mutate_bytes(data, rng)
        out.append((f"{fmt}-{k:03d}", data))
    return out


@pytest.mark.parametrize("fmt", ["mjcf", "urdf"])
def test_mutated_robot_files_parse_or_fail_cleanly(fmt, tmp_path):
    outcomes, slowest = fuzz_robot_files(fmt, tmp_path)
    assert outcomes["error"] > CASES_PER_FORMAT // 4  # the mutations do break files
    assert slowest < FILE_BOUND_S


def fuzz_robot_files(fmt: str, tmp_path: Path) -> tuple[dict, float]:
    """Run the robot-file cases of ``fmt``; returns the outcome counts and the slowest read."""
    suffix = {"mjcf": ".xml", "urdf": ".urdf"}[fmt]
    outcomes = {"robot": 0, "error": 0}
    slowest = 0.0
    for name, data in _cases(fmt):
        path = tmp_path / f"{name}{suffix}"
        path.write_bytes(data)
        t0 = time.perf_counter()
        try:
            robot = load_robot(path)
        except RobotFileError as exc:
            msg = str(exc)
            assert msg.startswith(str(path)), f"{name}: error does not name the file: {msg}"
            assert exc.line is not None or "<" in msg or "line" in msg, (
                f"{name}: error names no element or line: {msg}")
            outcomes["error"] += 1
        except Exception as exc:  # noqa: BLE001 - the defect this test looks for
            pytest.fail(f"{name}: {type(exc).__name__} instead of RobotFileError: {exc}"
                        f" (case kept at {path})")
        else:
            # accepted: MuJoCo must be able to compile what the reader made of it
            try:
                mujoco.MjModel.from_xml_string(to_mjcf(robot))
            except Exception as exc:  # noqa: BLE001
                pytest.fail(f"{name}: accepted, but MuJoCo cannot compile it: {exc} "
                            f"(case kept at {path})")
            outcomes["robot"] += 1
        dt = time.perf_counter() - t0
        slowest = max(slowest, dt)
        assert dt < FILE_BOUND_S, f"{name}: took {dt:.1f} s"
        path.unlink()
    return outcomes, slowest


# ----------------------------------------------------------------------------------------------
# run directories


def _json_mutations(doc, rng: random.Random):
    """One random change somewhere in a JSON document (in place, returns the document)."""
    paths = []

    def walk(x, trail):
        paths.append(trail)
        if isinstance(x, dict):
            for k, v in x.items():
                walk(v, trail + (k,))
        elif isinstance(x, list):
            for i, v in enumerate(x):
                walk(v, trail + (i,))

    walk(doc, ())
    trail = rng.choice(paths[1:])
    parent = doc
    for t in trail[:-1]:
        parent = parent[t]
    key = trail[-1]
    junk = [None, -1, 0, 10**30, 1e308, "x", "", [], {}, True, [[[[[]]]]], "../../etc/passwd",
            "/dev/zero", {"a": 1}, 1.5, -10**18]
    kind = rng.randrange(3)
    if kind == 0:
        parent[key] = rng.choice(junk)
    elif kind == 1 and isinstance(parent, dict):
        del parent[key]
    elif isinstance(parent, dict):
        parent[f"{key}_extra"] = rng.choice(junk)
    else:
        parent[key] = rng.choice(junk)
    return doc


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    from casnet_warp.api import train
    from casnet_warp.config import TrainConfig

    out = tmp_path_factory.mktemp("fuzzrun") / "run"
    return train(TrainConfig(out=str(out), seed=5, worlds_per_robot=1, task={"max_steps": 20},
                             hparams={"n_steps": 20}, backend="mujoco", total_steps=100,
                             eval_episodes=1, eval_splits=("train",), log_formats=("csv",)))


def _open_run(run: Path) -> None:
    """What ``eval``/``report`` read from a run before any episode: config, checkpoint
    (manifest, weights, cross-checks), eval.json, the analysis reader."""
    from casnet_warp.api import load_algorithm, read_eval
    from casnet_warp.rundir import load_run

    load_algorithm(run)
    read_eval(run)
    load_run(run)


RUN_CASES = 45


def test_mutated_run_directories_load_or_fail_cleanly(tiny_run, tmp_path):
    rng = random.Random(SEED)
    ok = bad = 0
    files = ["config.json", "checkpoint/checkpoint.json", "eval.json", "model", "progress.csv"]
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    for k in range(RUN_CASES):
        which = files[k % len(files)]
        if which == "model":
            p = next((run / "checkpoint").glob("model-*.safetensors"))
        else:
            p = run / which
        data = original = p.read_bytes()
        if p.suffix == ".json" and rng.random() < 0.7:
            doc = json.loads(data)
            if which == "config.json":
                doc["out"] = str(run)
            data = json.dumps(_json_mutations(doc, rng)).encode()
        else:
            data = _mutate_bytes(data, rng)
        p.write_bytes(data)
        t0 = time.perf_counter()
        try:
            _open_run(run)
            ok += 1
        except (ValueError, FileNotFoundError) as exc:
            assert str(exc), f"case {k} ({which}): empty message"
            bad += 1
        except Exception as exc:  # noqa: BLE001 - the defect this test looks for
            pytest.fail(f"case {k} ({which}): {type(exc).__name__}: {exc}")
        assert time.perf_counter() - t0 < 10.0, f"case {k} ({which}) took too long"
        p.write_bytes(original)
    assert bad > RUN_CASES // 4


# ----------------------------------------------------------------------------------------------
# the newer commands: a study's job records and meta.json (--report-only), option ranges

JOB_CASES = 80
REPO = Path(__file__).resolve().parents[1]


def _use_record(doc: dict) -> None:
    """What the report step does with a finished record's evaluations."""
    from experiments.report import eval_rows

    for tag, ev in (doc.get("evals") or {}).items():
        for row in eval_rows("reachers", ev.get("method") or "x", 1, tag, ev):
            assert row["episodes"] >= 1


def fuzz_study_records(tmp_path: Path, cases: int = JOB_CASES) -> dict:
    """Mutated copies of a committed job record and meta.json, read as --report-only reads
    them; returns counts per outcome."""
    from experiments.jobfiles import JobRecordError, read_job, read_meta

    rng = random.Random(SEED)
    src = REPO / "results" / "reachers"
    out = tmp_path / "study"
    (out / "jobs").mkdir(parents=True)
    job = (src / "jobs" / "casnet-s1.json").read_bytes()
    meta = (src / "meta.json").read_bytes()
    counts = {"read": 0, "refused": 0, "unfinished": 0}
    for k in range(cases):
        which, original = (("jobs/casnet-s1.json", job) if k % 4 else ("meta.json", meta))
        if rng.random() < 0.75:
            doc = json.loads(original)
            for _ in range(rng.randint(1, 3)):
                doc = _json_mutations(doc, rng)
            data = json.dumps(doc).encode()
        else:
            data = _mutate_bytes(original, rng)
        (out / which).write_bytes(data)
        (out / ("meta.json" if which != "meta.json" else "jobs/casnet-s1.json")).write_bytes(
            meta if which != "meta.json" else job)
        t0 = time.perf_counter()
        try:
            if which == "meta.json":
                m = read_meta(out)
                tuple(int(s) for s in m["seeds"]), float(m.get("budget_scale", 1.0))
                counts["read"] += 1
            else:
                doc = read_job(out, "casnet-s1")
                if doc is None:
                    counts["unfinished"] += 1
                else:
                    _use_record(doc)
                    counts["read"] += 1
        except JobRecordError as exc:
            assert str(exc) and str(out) in str(exc), f"case {k}: message names no file: {exc}"
            counts["refused"] += 1
        except Exception as exc:  # noqa: BLE001 - the defect this test looks for
            pytest.fail(f"case {k} ({which}): {type(exc).__name__}: {exc}")
        assert time.perf_counter() - t0 < 5.0, f"case {k} ({which}) took too long"
    return counts


def test_mutated_study_records_read_or_fail_cleanly(tmp_path):
    counts = fuzz_study_records(tmp_path)
    assert counts["refused"] > JOB_CASES // 4 and counts["read"] > 0


OPTION_JUNK = [0, 1, 2, 16, 320, 4096, 4097, 100_000, 100_001, -1, -(2**63), 2**32 - 1, 2**32,
               10**23, float("inf"), float("nan"), -0.0, 1e-300, 1000.0, 1000.5, True]


def test_option_ranges_accept_or_name_the_option():
    """Every count, size and seed of render and experiment, drawn from junk: accepted, or a
    ValueError naming the option; never another exception."""
    from casnet_warp.render import check_clip_options
    from experiments.jobfiles import check_study_options

    rng = random.Random(SEED)
    names = {"steps", "every", "seed", "keyframes", "width", "height", "seeds", "budget-scale",
             "jobs"}
    for _ in range(400):
        v = [rng.choice(OPTION_JUNK) for _ in range(6)]
        for fn in (lambda v=v: check_clip_options(*v, prefix="--"),
                   lambda v=v: check_study_options([v[0], v[1]], v[2], v[3], prefix="--")):
            try:
                fn()
            except ValueError as exc:
                msg = str(exc)
                assert any(msg.startswith(f"--{n}") or f"frame {n}" in msg for n in names), msg


if __name__ == "__main__":  # the figures quoted in docs/bad_input.md
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        for fmt in ("mjcf", "urdf"):
            t0 = time.perf_counter()
            counts, worst = fuzz_robot_files(fmt, Path(d))
            print(f"{fmt}: {CASES_PER_FORMAT} mutated files, {counts['robot']} parsed, "
                  f"{counts['error']} RobotFileError, slowest {worst:.2f} s, "
                  f"all {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        counts = fuzz_study_records(Path(d))
        print(f"study records: {JOB_CASES} mutated job records / meta.json, {counts}, "
              f"all {time.perf_counter() - t0:.1f} s")
