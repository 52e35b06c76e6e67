"""The crawler family against the authors' robot files and the paper's tables.

References:

* The authors' files ``CustomEnvs/Model xmls/2. Crawlers/<Kind>_<nn>.xml`` of
  github.com/Ashish017/CASNET at commit 73ec542c4c3fa1f97686796f0c385c71cad3e8d5, compiled by
  MuJoCo 4.0.1 (``mujoco.MjModel.from_xml_path``): :data:`AUTHORS` holds the numbers
  :func:`fingerprint` measured on each compiled file (the files themselves are not part of this
  repository). Each test compiles the project's own MJCF export and measures it the same way.
* The paper's two crawler tables, transcribed below (names, splits, symmetry, DOF per leg and
  the modification cells as printed); where the authors' file for a robot differs from its
  cell, the robot's ``tags["note"]`` says so and the test checks that the difference is real.
* MuJoCo C for standing: the torso stays above the authors' survival height.
"""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from robots import registry
from robots.crawler import make_crawler
from robots.dov import check_dov_limits, paper_limits
from robots.io import load_robot, robot_differences, save_robot
from robots.mjcf import to_mjcf
from robots.model import quat_to_mat
from tests.support import cli_run

# --- the paper's crawler tables ---------------------------------------------------------------
PAPER_CRAWLERS_SINGLE = """
Quadruped|10*|Radial|2|None
Quadruped|11*|Radial|2|3-DOF in L1
Quadruped|12|Radial|2|3-DOF in L1, L2
Quadruped|13|Radial|3|2-DOF in L4
Quadruped|14|Radial|3|None
Quadruped|20|Bilateral|2|None
Quadruped|21*|Bilateral|2|3-DOF in L1
Quadruped|22*|Bilateral|2|3-DOF in L2
Quadruped|23|Bilateral|2|3-DOF in L3
Quadruped|24|Bilateral|2|3-DOF in L4
Quadruped|25|Bilateral|3|2-DOF in L2, L4
Quadruped|26*|Bilateral|3|None
Quadruped|31|Bilateral|2|Modified C1,T1,T4 ranges
Quadruped|32*|Bilateral|2|Modified C3,C4,T2 ranges
Quadruped|33*|Bilateral|2|Modified C1,C2,C3 ranges
Quadruped|34|Bilateral|2|Modified C3,C4,T4 ranges
Quadruped|35|Bilateral|2|Modified C2,T1,T2 ranges
Quadruped|41|Radial|2|Modified C1,T3,T4 lengths
Quadruped|42|Radial|2|Modified C2,C3,T3 lengths
Quadruped|43*|Radial|2|Modified C1,C2,T4 lengths
Quadruped|44*|Radial|2|Modified C1,T2,T4 lengths
Quadruped|45|Radial|2|Modified C2,C3,T1 lengths
Hexapod|10*|Radial|2|None
Hexapod|11*|Radial|2|3-DOF in L2
Hexapod|12|Radial|2|3-DOF in L2, L6
Hexapod|13|Radial|2|3-DOF in L2, L4, L6
Hexapod|14|Radial|3|2-DOF in L3, L5
Hexapod|15|Radial|3|2-DOF in L5
Hexapod|16*|Radial|3|None
Hexapod|20|Bilateral|2|None
Hexapod|21*|Bilateral|2|3-DOF in L1
Hexapod|22*|Bilateral|2|3-DOF in L1, L3
Hexapod|23|Bilateral|3|2-DOF in L2, L4, L6
Hexapod|24|Bilateral|3|2-DOF in L4, L6
Hexapod|25*|Bilateral|3|2-DOF in L6
Hexapod|26|Bilateral|3|None
Hexapod|31|Radial|2|Modified C1,C6,T2 ranges
Hexapod|32*|Radial|2|Modified C3,T3,T4 ranges
Hexapod|33*|Radial|2|Modified T1,T3,T5 ranges
Hexapod|34|Radial|2|Modified C2,C5,T6 ranges
Hexapod|35|Radial|2|Modified C2,T3,T4 ranges
Hexapod|41|Bilateral|2|Modified C1,C2,C6 lengths
Hexapod|42|Bilateral|2|Modified C6,T3,T5 lengths
Hexapod|43*|Bilateral|2|Modified C3,C4,T4 lengths
Hexapod|44*|Bilateral|2|Modified C5,T1,T6 lengths
Hexapod|45|Bilateral|2|Modified C1,T2,T5 lengths
"""

# Second table (multiple DOVs), as structured data: leg DOF changes, moved leg bases, changed
# lengths, changed ranges. Hexapod-v53's "F2 length" is T2 here: its L2 has no femur (the
# project's documented reading).
PAPER_CRAWLERS_MULTI = {
    "Quadruped-v51": ("Radial", 2, {}, {1}, {"T1"}, {"C3", "T4"}),
    "Quadruped-v52": ("Bilateral", 2, {3: 3}, set(), {"F3"}, {"C2", "T1"}),
    "Quadruped-v53": ("Radial", 3, {4: 2}, {3, 4}, {"F3"}, {"F1"}),
    "Quadruped-v54": ("Radial", 3, {}, {3}, {"F1"}, {"T2"}),
    "Quadruped-v55": ("Radial", 3, {1: 2, 3: 2}, set(), {"F4"}, {"C2", "T1", "F4"}),
    "Hexapod-v51": ("Radial", 2, {2: 3, 6: 3}, set(), {"T2", "C4"}, {"C1", "F6"}),
    "Hexapod-v52": ("Radial", 2, {2: 3}, set(), {"F2"}, {"T5"}),
    "Hexapod-v53": ("Radial", 2, {}, {5}, {"T2"}, {"C1", "T1"}),
    "Hexapod-v54": ("Bilateral", 3, {2: 2, 4: 2, 6: 2}, {4}, {"F3"}, {"C3", "T3"}),
    "Hexapod-v55": ("Bilateral", 3, {}, {6}, set(), {"C3", "T3", "F2"}),
}


def _parse_single(cell: str):
    """(leg dof changes, moved bases, lengths, ranges) of a single-DOV modification cell."""
    if cell == "None":
        return {}, set(), set(), set()
    m = re.fullmatch(r"([23])-DOF in (.+)", cell)
    if m:
        return {int(x.strip()[1:]): int(m.group(1)) for x in m.group(2).split(",")}, set(), \
            set(), set()
    m = re.fullmatch(r"Modified (.+) (ranges|lengths)", cell)
    assert m, cell
    parts = {x.strip() for x in m.group(1).split(",")}
    return {}, set(), parts if m.group(2) == "lengths" else set(), \
        parts if m.group(2) == "ranges" else set()


def _paper_crawlers():
    rows = {}
    for line in PAPER_CRAWLERS_SINGLE.strip().splitlines():
        kind, suffix, sym, dof, cell = line.split("|")
        name = f"{kind}-v{suffix.rstrip('*')}"
        rows[name] = (sym.lower(), int(dof), suffix.endswith("*"), *_parse_single(cell))
    for name, (sym, dof, dofs, bases, lengths, ranges) in PAPER_CRAWLERS_MULTI.items():
        rows[name] = (sym.lower(), dof, False, dofs, bases, lengths, ranges)
    return rows


PAPER_CRAWLER_ROWS = _paper_crawlers()
PART = {"coxa": "C", "femur": "F", "tibia": "T"}


# --- reachers ---------------------------------------------------------------------------------

# The authors' training crawlers (``2. Crawlers/CASNET_policy/parameters.py``, mode "train").
AUTHORS_TRAIN = {
    "Quadruped-v10", "Quadruped-v11", "Quadruped-v21", "Quadruped-v22", "Quadruped-v26",
    "Quadruped-v32", "Quadruped-v33", "Quadruped-v43", "Quadruped-v44", "Hexapod-v10",
    "Hexapod-v11", "Hexapod-v16", "Hexapod-v21", "Hexapod-v22", "Hexapod-v25", "Hexapod-v32",
    "Hexapod-v33", "Hexapod-v43", "Hexapod-v44",
}

# fingerprint() of each authors' file (see the module docstring): total mass (kg), actuators,
# mean gear (N m), leg reach (m, farthest capsule end from the torso centre in the horizontal
# plane, hinges at 0), torso start height (m), sums of the hinges' lower and upper limits
# (deg), sum of the hinge anchors' distances from the torso centre (m, hinges at 0).
AUTHORS = {
    "Quadruped-v10": (0.6374, 8, 150.0, 1.1314, 0.75, -80.0, 480.0, 3.3941),
    "Quadruped-v11": (0.658, 9, 150.0, 1.4142, 0.75, -110.0, 510.0, 4.2426),
    "Quadruped-v12": (0.6785, 10, 150.0, 1.4142, 0.75, -140.0, 540.0, 5.0912),
    "Quadruped-v13": (0.699, 11, 150.0, 1.4142, 0.75, -170.0, 570.0, 5.9397),
    "Quadruped-v14": (0.7195, 12, 150.0, 1.4142, 0.75, -200.0, 600.0, 6.7882),
    "Quadruped-v20": (0.7795, 8, 150.0, 1.2748, 0.75, -80.0, 480.0, 5.5279),
    "Quadruped-v21": (0.801, 9, 150.0, 1.5508, 0.75, -110.0, 510.0, 6.5403),
    "Quadruped-v22": (0.801, 9, 150.0, 1.5508, 0.75, -110.0, 510.0, 6.5403),
    "Quadruped-v23": (0.801, 9, 150.0, 1.5508, 0.75, -110.0, 510.0, 6.5403),
    "Quadruped-v24": (0.801, 9, 150.0, 1.5508, 0.75, -110.0, 510.0, 6.5403),
    "Quadruped-v25": (0.8225, 10, 150.0, 1.5508, 0.75, -140.0, 540.0, 7.5527),
    "Quadruped-v26": (0.8655, 12, 150.0, 1.5508, 0.75, -200.0, 600.0, 9.5776),
    "Quadruped-v31": (0.7795, 8, 150.0, 1.2748, 0.75, -45.0, 465.0, 5.5279),
    "Quadruped-v32": (0.7795, 8, 150.0, 1.2748, 0.75, -100.0, 480.0, 5.5279),
    "Quadruped-v33": (0.7795, 8, 150.0, 1.2748, 0.75, -60.0, 455.0, 5.5279),
    "Quadruped-v34": (0.7795, 8, 150.0, 1.2748, 0.75, -80.0, 450.0, 5.5279),
    "Quadruped-v35": (0.7795, 8, 150.0, 1.2748, 0.75, -90.0, 445.0, 5.5279),
    "Quadruped-v41": (0.6412, 8, 150.0, 1.3294, 0.75, -80.0, 480.0, 3.4316),
    "Quadruped-v42": (0.6534, 8, 150.0, 1.4991, 0.75, -80.0, 480.0, 3.4507),
    "Quadruped-v43": (0.6478, 8, 150.0, 1.2869, 0.75, -80.0, 480.0, 3.6628),
    "Quadruped-v44": (0.6422, 8, 150.0, 1.2869, 0.75, -80.0, 480.0, 3.4648),
    "Quadruped-v45": (0.635, 8, 150.0, 1.1738, 0.75, -80.0, 480.0, 3.3941),
    "Quadruped-v51": (0.6483, 8, 150.0, 1.3225, 0.75, -68.0, 460.0, 3.5506),
    "Quadruped-v52": (0.7993, 9, 150.0, 1.607, 0.75, -113.0, 506.0, 6.5304),
    "Quadruped-v53": (0.7121, 11, 150.0, 1.5135, 0.75, -190.0, 590.0, 6.4437),
    "Quadruped-v54": (0.7187, 12, 150.0, 1.4708, 0.75, -190.0, 575.0, 6.8024),
    "Quadruped-v55": (0.8281, 10, 150.0, 1.6447, 0.75, -190.0, 540.0, 7.638),
    "Hexapod-v10": (0.7925, 12, 150.0, 1.1312, 0.75, -120.0, 720.0, 5.0903),
    "Hexapod-v11": (0.813, 13, 150.0, 1.414, 0.75, -150.0, 750.0, 5.9387),
    "Hexapod-v12": (0.8335, 14, 150.0, 1.414, 0.75, -180.0, 780.0, 6.787),
    "Hexapod-v13": (0.854, 15, 150.0, 1.414, 0.75, -210.0, 810.0, 7.6354),
    "Hexapod-v14": (0.8745, 16, 150.0, 1.414, 0.75, -240.0, 840.0, 8.4838),
    "Hexapod-v15": (0.8951, 17, 150.0, 1.414, 0.75, -270.0, 870.0, 9.3322),
    "Hexapod-v16": (0.9156, 18, 150.0, 1.414, 0.75, -300.0, 900.0, 10.1806),
    "Hexapod-v20": (0.9367, 12, 150.0, 1.2748, 0.75, -120.0, 720.0, 7.1279),
    "Hexapod-v21": (0.9582, 13, 150.0, 1.5508, 0.75, -150.0, 750.0, 8.1403),
    "Hexapod-v22": (0.9797, 14, 150.0, 1.5508, 0.75, -180.0, 780.0, 9.1527),
    "Hexapod-v23": (1.0012, 15, 150.0, 1.5508, 0.75, -210.0, 810.0, 10.0027),
    "Hexapod-v24": (1.0227, 16, 150.0, 1.5508, 0.75, -240.0, 840.0, 10.8527),
    "Hexapod-v25": (1.0442, 17, 150.0, 1.5508, 0.75, -270.0, 870.0, 11.8651),
    "Hexapod-v26": (1.0657, 18, 150.0, 1.5508, 0.75, -300.0, 900.0, 12.8776),
    "Hexapod-v31": (0.7925, 12, 150.0, 1.1312, 0.75, -120.0, 695.0, 5.0903),
    "Hexapod-v32": (0.7925, 12, 150.0, 1.1312, 0.75, -90.0, 670.0, 5.0903),
    "Hexapod-v33": (0.7925, 12, 150.0, 1.1312, 0.75, -75.0, 695.0, 5.0903),
    "Hexapod-v34": (0.7925, 12, 150.0, 1.1312, 0.75, -75.0, 690.0, 5.0903),
    "Hexapod-v35": (0.7925, 12, 150.0, 1.1312, 0.75, -160.0, 720.0, 5.0903),
    "Hexapod-v41": (0.9424, 12, 150.0, 1.384, 0.75, -120.0, 720.0, 7.2261),
    "Hexapod-v42": (0.922, 12, 150.0, 1.2748, 0.75, -120.0, 720.0, 7.0482),
    "Hexapod-v43": (0.9299, 12, 150.0, 1.2748, 0.75, -120.0, 720.0, 7.1594),
    "Hexapod-v44": (0.9412, 12, 150.0, 1.4577, 0.75, -120.0, 720.0, 7.3779),
    "Hexapod-v45": (0.9328, 12, 150.0, 1.4116, 0.75, -120.0, 720.0, 7.2403),
    "Hexapod-v51": (0.8447, 14, 150.0, 1.4984, 0.75, -167.0, 782.0, 6.787),
    "Hexapod-v52": (0.8138, 13, 150.0, 1.4812, 0.75, -165.0, 725.0, 6.2319),
    "Hexapod-v53": (0.9302, 18, 150.0, 1.5554, 0.75, -330.0, 890.0, 10.722),
    "Hexapod-v54": (1.0199, 15, 150.0, 1.6919, 0.75, -230.0, 800.0, 10.4847),
    "Hexapod-v55": (1.0583, 17, 150.0, 1.5508, 0.75, -260.0, 875.0, 12.1001),
}


def fingerprint(m) -> tuple:
    """The numbers of :data:`AUTHORS` measured on a compiled MuJoCo model."""
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[7:] = 0.0
    mujoco.mj_kinematics(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    p0 = d.xpos[torso]
    reach = 0.0
    for g in range(m.ngeom):
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            continue
        ax = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
        for end in (d.geom_xpos[g] - ax, d.geom_xpos[g] + ax):
            reach = max(reach, float(np.linalg.norm((end - p0)[:2])))
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    return (
        float(m.body_subtreemass[torso]), int(m.nu), float(np.mean(m.actuator_gear[:, 0])),
        reach, float(m.body_pos[torso][2]),
        sum(math.degrees(m.jnt_range[j][0]) for j in hinges),
        sum(math.degrees(m.jnt_range[j][1]) for j in hinges),
        sum(float(np.linalg.norm(d.xanchor[j] - p0)) for j in hinges),
    )


def _compiled(name: str):
    return mujoco.MjModel.from_xml_string(to_mjcf(registry.get(name)))


@pytest.mark.parametrize("name", list(AUTHORS))
def test_matches_the_authors_file(name):
    mass, nu, gear, reach, z0, lo, hi, anchors = fingerprint(_compiled(name))
    a_mass, a_nu, a_gear, a_reach, a_z0, a_lo, a_hi, a_anchors = AUTHORS[name]
    # the authors' values are rounded to 4 decimals (2 for degrees), their lengths to 0.1 mm
    assert mass == pytest.approx(a_mass, abs=2e-4)
    assert (nu, gear, z0) == (a_nu, a_gear, a_z0)
    assert reach == pytest.approx(a_reach, abs=5e-4)
    assert (lo, hi) == (pytest.approx(a_lo, abs=0.01), pytest.approx(a_hi, abs=0.01))
    assert anchors == pytest.approx(a_anchors, abs=3e-3)


def test_quadruped_v10_export_within_ten_percent_of_the_authors_ant(tmp_path, capsys):
    # The acceptance check, on the command line's own export.
    out = tmp_path / "q10.xml"
    rc, _, err = cli_run(capsys, "robots", "export", "Quadruped-v10", "--format", "mjcf",
                         "-o", str(out))
    assert rc == 0, err
    mass, _, gear, reach, z0, *_ = fingerprint(mujoco.MjModel.from_xml_path(str(out)))
    a_mass, _, a_gear, a_reach, a_z0, *_ = AUTHORS["Quadruped-v10"]  # 0.6374 kg, 150, 1.1314 m
    for ours, theirs in ((mass, a_mass), (gear, a_gear), (reach, a_reach), (z0, a_z0)):
        assert abs(ours - theirs) <= 0.10 * theirs
        assert ours == pytest.approx(theirs, rel=1e-3)  # in fact the same robot


def test_counts_and_splits():
    fam = registry.family("crawler")
    assert [r.name for r in fam.robots] == list(PAPER_CRAWLER_ROWS)
    assert set(AUTHORS) == set(PAPER_CRAWLER_ROWS)
    starred = {n for n, row in PAPER_CRAWLER_ROWS.items() if row[2]}
    assert starred == AUTHORS_TRAIN
    assert {r.name for r in fam.train} == starred and len(fam.test) == 37
    assert registry.names("crawler", "ood") == []


def _differing_parts(r, nominal) -> tuple[dict, set, set, set]:
    dofs, bases, lengths, ranges = {}, set(), set(), set()
    for k, (limb, ref) in enumerate(zip(r.limbs, nominal.limbs, strict=True), start=1):
        if limb.dof != ref.dof:
            dofs[k] = limb.dof
        if not np.allclose(limb.base_pos, ref.base_pos, atol=1e-9):
            bases.add(k)
        ref3 = {lk.name.rsplit("_", 1)[1]: lk for lk in ref.links}
        # a knee added by a DOF change has the nominal knee's values
        ref3.setdefault("femur", make_crawler("n3", r.n_legs, r.tags["symmetry"], 3)
                        .limbs[k - 1].links[1])
        for lk in limb.links:
            role = lk.name.rsplit("_", 1)[1]
            part = PART[role] + str(k)
            if abs(lk.length - ref3[role].length) > 1e-9:
                lengths.add(part)
            if lk.joint.range != pytest.approx(ref3[role].joint.range, abs=1e-12):
                ranges.add(part)
    return dofs, bases, lengths, ranges


@pytest.mark.parametrize("name", list(PAPER_CRAWLER_ROWS))
def test_modifications_against_the_paper_table(name):
    sym, dof, _, *paper = PAPER_CRAWLER_ROWS[name]
    r = registry.get(name)
    n_legs = 4 if name.startswith("Quadruped") else 6
    assert r.n_legs == n_legs and r.tags["dof_per_leg"] == dof
    assert r.tags["dov_group"] == f"{name.split('-')[0]}-v{name[-2]}x"
    nominal = make_crawler("nominal", n_legs, r.tags["symmetry"], dof)
    found = list(_differing_parts(r, nominal))
    assert r.tags["leg_dofs"] == [limb.dof for limb in r.limbs]
    if "note" not in r.tags:
        assert r.tags["symmetry"] == sym
        assert found == paper, name
    else:
        # the authors' file differs from the paper's cell: the note is needed
        assert found != paper or r.tags["symmetry"] != sym, name


def _azimuth(limb) -> float:
    return math.atan2(limb.base_pos[1], limb.base_pos[0])


@pytest.mark.parametrize("name", registry.names("crawler"))
def test_legs_clockwise_from_front_right_and_symmetric(name):
    r = registry.get(name)
    cw = [math.degrees(math.pi / 2 - _azimuth(limb)) % 360.0 for limb in r.limbs]
    assert all(0 < a < 360 for a in cw) and cw == sorted(cw), cw
    assert r.limbs[0].base_pos[0] > 0 and r.limbs[0].base_pos[1] > 0
    moved = any("base at" in m for m in r.tags["modifications"])
    for limb in r.limbs:
        x = quat_to_mat(limb.base_quat)[:, 0]
        assert abs(x[2]) < 1e-12
        h = math.atan2(x[1], x[0])
        if r.tags["symmetry"] == "radial":
            if not any(m.startswith(f"L{limb.name[3:]} base") for m in r.tags["modifications"]):
                assert math.cos(h - _azimuth(limb)) == pytest.approx(1.0)
        else:
            side = 1.0 if limb.base_pos[0] > 0 else -1.0
            assert (math.cos(h), math.sin(h)) == pytest.approx((side, 0.0), abs=1e-12)
    if not moved:  # mirror-symmetric about the y-z plane
        pts = {(round(limb.base_pos[0], 9), round(limb.base_pos[1], 9)) for limb in r.limbs}
        assert pts == {(round(-x, 9) + 0.0, y) for x, y in pts}


def test_physical_values():
    for r in registry.family("crawler").robots:
        o = r.options
        assert (o.timestep, o.integrator, o.frame_skip, o.ground) == (0.01, "RK4", 5, True)
        assert r.base.floating and r.base.pos == (0.0, 0.0, 0.75)
        assert r.tags["healthy_min_z"] == 0.2 and "healthy_max_z" not in r.tags
        if r.tags["symmetry"] == "radial":
            assert (r.base.box, r.base.radius) == (None, 0.25)
        else:
            assert r.base.box == (0.25, 0.55, 0.07)
        for limb in r.limbs:
            side = 1.0 if limb.base_pos[0] > 0 else -1.0
            for lk in limb.links:
                assert (lk.actuator.gear, lk.actuator.ctrlrange) == (150.0, (-1.0, 1.0))
                j = lk.joint
                assert (j.armature, j.damping, j.frictionloss) == (1.0, 1.0, 0.0)
                assert (lk.radius, lk.density, lk.inertial) == (0.06, 5.0, None)
                assert j.axis == ((0.0, 0.0, side) if lk.name.endswith("coxa") else
                                  (0.0, 1.0, 0.0))
        check_dov_limits(r, "crawler")


def test_dov_limits_are_the_span_of_the_files():
    lim = paper_limits("crawler")
    lengths = [lk.length for r in registry.family("crawler").robots for lk in r.links]
    spans = [lk.joint.span for r in registry.family("crawler").robots for lk in r.links]
    assert lim.link_length.lo <= min(lengths) < lim.link_length.lo + 0.01
    assert max(lengths) == pytest.approx(lim.link_length.hi)
    assert (min(spans), max(spans)) == pytest.approx((lim.joint_span.lo, lim.joint_span.hi))


def test_box_torso_round_trips_and_compiles_as_a_box(tmp_path):
    r = registry.get("Quadruped-v20")
    m = mujoco.MjModel.from_xml_string(to_mjcf(r))
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "torso_geom")
    assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    assert tuple(m.geom_size[g]) == pytest.approx((0.25, 0.55, 0.07))
    for name in ("Quadruped-v20", "Hexapod-v54", "Quadruped-v10"):
        robot = registry.get(name)
        for suffix in ("xml", "urdf"):
            path = save_robot(robot, tmp_path / f"{name}.{suffix}")
            back = load_robot(path, floating=True) if suffix == "urdf" else load_robot(path)
            assert robot_differences(robot, back) == [], (name, suffix)


def test_torso_mass_by_hand():
    # Quadruped-v10: a sphere of radius 0.25 and four capsules (radius 0.06, length
    # 0.2 sqrt 2) from its centre, density 5.
    r = registry.get("Quadruped-v10")
    cap = 5.0 * (math.pi * 0.06**2 * 0.2 * math.sqrt(2) + 4 / 3 * math.pi * 0.06**3)
    assert r.base.inertial.mass == pytest.approx(5.0 * 4 / 3 * math.pi * 0.25**3 + 4 * cap)


@pytest.mark.parametrize("name", registry.names("crawler"))
def test_stands_above_the_survival_height_under_zero_control(name):
    m = _compiled(name)
    d = mujoco.MjData(m)
    zs = []
    for _ in range(int(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        zs.append(d.qpos[2])
    assert np.isfinite(d.qpos).all()
    assert min(zs) > 0.2, min(zs)
