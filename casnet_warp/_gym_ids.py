"""The gymnasium ids ``import casnet_warp`` registers, as plain names, so that registering them
builds no robot (building the three families takes about a second).

The list must equal ``robots.registry.names()``; ``tests/test_envs.py`` checks that and prints
the list to paste here when a robot is added.
"""

ROBOT_NAMES: tuple[str, ...] = (
    "Reacher-v10", "Reacher-v11", "Reacher-v12", "Reacher-v20", "Reacher-v21", "Reacher-v22",
    "Reacher-v30", "Reacher-v31", "Reacher-v32", "Reacher-v40", "Reacher-v41", "Reacher-v42",
    "Reacher-v50", "Reacher-v51", "Reacher-v52", "Reacher-v60", "Reacher-v61", "Reacher-v62",
    "Quadruped-v10", "Quadruped-v11", "Quadruped-v12", "Quadruped-v13", "Quadruped-v14",
    "Quadruped-v20", "Quadruped-v21", "Quadruped-v22", "Quadruped-v23", "Quadruped-v24",
    "Quadruped-v25", "Quadruped-v26", "Quadruped-v31", "Quadruped-v32", "Quadruped-v33",
    "Quadruped-v34", "Quadruped-v35", "Quadruped-v41", "Quadruped-v42", "Quadruped-v43",
    "Quadruped-v44", "Quadruped-v45", "Hexapod-v10", "Hexapod-v11", "Hexapod-v12", "Hexapod-v13",
    "Hexapod-v14", "Hexapod-v15", "Hexapod-v16", "Hexapod-v20", "Hexapod-v21", "Hexapod-v22",
    "Hexapod-v23", "Hexapod-v24", "Hexapod-v25", "Hexapod-v26", "Hexapod-v31", "Hexapod-v32",
    "Hexapod-v33", "Hexapod-v34", "Hexapod-v35", "Hexapod-v41", "Hexapod-v42", "Hexapod-v43",
    "Hexapod-v44", "Hexapod-v45", "Quadruped-v51", "Quadruped-v52", "Quadruped-v53",
    "Quadruped-v54", "Quadruped-v55", "Hexapod-v51", "Hexapod-v52", "Hexapod-v53", "Hexapod-v54",
    "Hexapod-v55", "Manipulator-v5-00", "Manipulator-v5-01", "Manipulator-v5-02",
    "Manipulator-v5-03", "Manipulator-v5-04", "Manipulator-v5-05", "Manipulator-v5-06",
    "Manipulator-v5-07", "Manipulator-v5-08", "Manipulator-v5-09", "Manipulator-v5-10",
    "Manipulator-v5-11", "Manipulator-v5-12", "Manipulator-v5-13", "Manipulator-v5-14",
    "Manipulator-v5-15", "Manipulator-v5-16", "Manipulator-v5-17", "Manipulator-v5-18",
    "Manipulator-v5-19", "Manipulator-v5-20", "Manipulator-v5-21", "Manipulator-v5-22",
    "Manipulator-v5-23", "Manipulator-v5-24", "Manipulator-v5-25", "Manipulator-v5-26",
    "Manipulator-v5-27", "Manipulator-v5-28", "Manipulator-v5-29", "Manipulator-v5-30",
    "Manipulator-v5-31", "Manipulator-v5-32", "Manipulator-v5-33", "Manipulator-v5-34",
    "Manipulator-v5-35", "Manipulator-v5-36", "Manipulator-v5-37", "Manipulator-v5-38",
    "Manipulator-v5-39", "Manipulator-v5-40", "Manipulator-v5-41", "Manipulator-v5-42",
    "Manipulator-v5-43", "Manipulator-v5-44", "Manipulator-v5-45", "Manipulator-v5-46",
    "Manipulator-v5-47", "Manipulator-v5-48", "Manipulator-v5-49", "Manipulator-v5-50",
    "Manipulator-v5-51", "Manipulator-v5-52", "Manipulator-v5-53", "Manipulator-v5-54",
    "Manipulator-v5-55", "Manipulator-v5-56", "Manipulator-v5-57", "Manipulator-v5-58",
    "Manipulator-v5-59", "Manipulator-v5-60", "Manipulator-v5-61", "Manipulator-v5-62",
    "Manipulator-v5-63", "Manipulator-v5-64", "Manipulator-v5-65", "Manipulator-v5-66",
    "Manipulator-v5-67", "Manipulator-v5-68", "Manipulator-v5-69", "Manipulator-v5-70",
    "Manipulator-v5-71", "Manipulator-v5-72", "Manipulator-v5-73", "Manipulator-v5-74",
    "Manipulator-v5-75", "Manipulator-v5-76", "Manipulator-v5-77", "Manipulator-v5-78",
    "Manipulator-v5-79", "Manipulator-v5-80", "Manipulator-v5-81", "Manipulator-v5-82",
    "Manipulator-v5-83", "Manipulator-v5-84", "Manipulator-v5-85", "Manipulator-v5-86",
    "Manipulator-v5-87", "Manipulator-v5-88", "Manipulator-v5-89", "Manipulator-v6-00",
    "Manipulator-v6-01", "Manipulator-v6-02", "Manipulator-v6-03", "Manipulator-v6-04",
    "Manipulator-v6-05", "Manipulator-v6-06", "Manipulator-v6-07", "Manipulator-v6-08",
    "Manipulator-v6-09", "Manipulator-v6-10", "Manipulator-v6-11", "Manipulator-v6-12",
    "Manipulator-v6-13", "Manipulator-v6-14", "Manipulator-v6-15", "Manipulator-v6-16",
    "Manipulator-v6-17", "Manipulator-v6-18", "Manipulator-v6-19", "Manipulator-v6-20",
    "Manipulator-v6-21", "Manipulator-v6-22", "Manipulator-v6-23", "Manipulator-v6-24",
    "Manipulator-v6-25", "Manipulator-v6-26", "Manipulator-v6-27", "Manipulator-v6-28",
    "Manipulator-v6-29", "Manipulator-v6-30", "Manipulator-v6-31", "Manipulator-v6-32",
    "Manipulator-v6-33", "Manipulator-v6-34", "Manipulator-v6-35", "Manipulator-v6-36",
    "Manipulator-v6-37", "Manipulator-v6-38", "Manipulator-v6-39", "Manipulator-v6-40",
    "Manipulator-v6-41", "Manipulator-v6-42", "Manipulator-v6-43", "Manipulator-v6-44",
    "Manipulator-v6-45", "Manipulator-v6-46", "Manipulator-v6-47", "Manipulator-v6-48",
    "Manipulator-v6-49", "Manipulator-v6-50", "Manipulator-v6-51", "Manipulator-v6-52",
    "Manipulator-v6-53", "Manipulator-v6-54", "Manipulator-v6-55", "Manipulator-v6-56",
    "Manipulator-v6-57", "Manipulator-v6-58", "Manipulator-v6-59", "Manipulator-v6-60",
    "Manipulator-v6-61", "Manipulator-v6-62", "Manipulator-v6-63", "Manipulator-v6-64",
    "Manipulator-v6-65", "Manipulator-v6-66", "Manipulator-v6-67", "Manipulator-v6-68",
    "Manipulator-v6-69", "Manipulator-v6-70", "Manipulator-v6-71", "Manipulator-v6-72",
    "Manipulator-v6-73", "Manipulator-v6-74", "Manipulator-v6-75", "Manipulator-v6-76",
    "Manipulator-v6-77", "Manipulator-v6-78", "Manipulator-v6-79", "Manipulator-v6-80",
    "Manipulator-v6-81", "Manipulator-v6-82", "Manipulator-v6-83", "Manipulator-v6-84",
    "Manipulator-v6-85", "Manipulator-v6-86", "Manipulator-v6-87", "Manipulator-v6-88",
    "Manipulator-v6-89", "Manipulator-v7-00", "Manipulator-v7-01", "Manipulator-v7-02",
    "Manipulator-v7-03", "Manipulator-v7-04", "Manipulator-v7-05", "Manipulator-v7-06",
    "Manipulator-v7-07", "Manipulator-v7-08", "Manipulator-v7-09", "Manipulator-v7-10",
    "Manipulator-v7-11", "Manipulator-v7-12", "Manipulator-v7-13", "Manipulator-v7-14",
    "Manipulator-v7-15", "Manipulator-v7-16", "Manipulator-v7-17", "Manipulator-v7-18",
    "Manipulator-v7-19", "Manipulator-v7-20", "Manipulator-v7-21", "Manipulator-v7-22",
    "Manipulator-v7-23", "Manipulator-v7-24", "Manipulator-v7-25", "Manipulator-v7-26",
    "Manipulator-v7-27", "Manipulator-v7-28", "Manipulator-v7-29", "Manipulator-v7-30",
    "Manipulator-v7-31", "Manipulator-v7-32", "Manipulator-v7-33", "Manipulator-v7-34",
    "Manipulator-v7-35", "Manipulator-v7-36", "Manipulator-v7-37", "Manipulator-v7-38",
    "Manipulator-v7-39", "Manipulator-v7-40", "Manipulator-v7-41", "Manipulator-v7-42",
    "Manipulator-v7-43", "Manipulator-v7-44", "Manipulator-v7-45", "Manipulator-v7-46",
    "Manipulator-v7-47", "Manipulator-v7-48", "Manipulator-v7-49", "Manipulator-v7-50",
    "Manipulator-v7-51", "Manipulator-v7-52", "Manipulator-v7-53", "Manipulator-v7-54",
    "Manipulator-v7-55", "Manipulator-v7-56", "Manipulator-v7-57", "Manipulator-v7-58",
    "Manipulator-v7-59", "Manipulator-v7-60", "Manipulator-v7-61", "Manipulator-v7-62",
    "Manipulator-v7-63", "Manipulator-v7-64", "Manipulator-v7-65", "Manipulator-v7-66",
    "Manipulator-v7-67", "Manipulator-v7-68", "Manipulator-v7-69", "Manipulator-v7-70",
    "Manipulator-v7-71", "Manipulator-v7-72", "Manipulator-v7-73", "Manipulator-v7-74",
    "Manipulator-v7-75", "Manipulator-v7-76", "Manipulator-v7-77", "Manipulator-v7-78",
    "Manipulator-v7-79", "Manipulator-v7-80", "Manipulator-v7-81", "Manipulator-v7-82",
    "Manipulator-v7-83", "Manipulator-v7-84", "Manipulator-v7-85", "Manipulator-v7-86",
    "Manipulator-v7-87", "Manipulator-v7-88", "Manipulator-v7-89"
)

NAMESPACE = "casnet_warp"
ENTRY_POINT = "casnet_warp.envs.single:CasnetEnv"


def register() -> None:
    """Register ``casnet_warp/<name>`` for every robot name above (idempotent). Only the spec
    is stored: the env, its robot and its simulator are built by ``gymnasium.make``."""
    import gymnasium

    for name in ROBOT_NAMES:
        eid = f"{NAMESPACE}/{name}"
        if eid not in gymnasium.registry:
            # No TimeLimit: the env truncates at its task's max_steps itself.
            gymnasium.register(id=eid, entry_point=ENTRY_POINT, kwargs={"robot": name})
