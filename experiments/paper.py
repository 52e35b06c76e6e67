"""The paper's own numbers, transcribed from its tables (the CASNET paper, section
"Experiments": Tables "Performance comparison: Reacher domain", "... Crawler-robots domain",
"... Manipulator domain", and the text of "Out of distribution generalization and
retraining"). (mean, std) per row and method; "Cumulative" is the paper's bottom row.
"""

from __future__ import annotations

from casnet_warp.config import METHOD_NAMES

__all__ = ["REACHERS", "CRAWLERS", "MANIPULATORS", "RETRAINING_LOSS_PCT", "RETRAINING_DATA_PCT",
           "METHODS"]

#: The methods of the paper's tables, in its column order (names: ``config.METHOD_NAMES``).
METHODS = tuple(METHOD_NAMES[p] for p in ("expert", "casnet", "hcp_i"))

#: Table "Performance comparison: Reacher domain" (average return +- std, test reachers).
REACHERS: dict[str, dict[str, tuple[float, float]]] = {
    "Reacher-v11": {"Expert": (-68.1, 3.2), "CASNET": (-48.6, 5.5), "HCP-I": (-62.1, 5.5)},
    "Reacher-v12": {"Expert": (-42.7, 4.0), "CASNET": (-33.5, 2.3), "HCP-I": (-42.0, 1.9)},
    "Reacher-v21": {"Expert": (-72.4, 1.5), "CASNET": (-58.3, 2.7), "HCP-I": (-65.1, 3.6)},
    "Reacher-v22": {"Expert": (-80.8, 2.2), "CASNET": (-65.7, 3.3), "HCP-I": (-72.7, 4.6)},
    "Reacher-v31": {"Expert": (-85.0, 3.1), "CASNET": (-65.1, 1.7), "HCP-I": (-77.7, 5.4)},
    "Reacher-v32": {"Expert": (-99.1, 2.4), "CASNET": (-78.6, 4.7), "HCP-I": (-91.4, 5.2)},
    "Reacher-v41": {"Expert": (-102.3, 3.0), "CASNET": (-74.6, 2.3), "HCP-I": (-90.5, 4.1)},
    "Reacher-v42": {"Expert": (-106.0, 3.9), "CASNET": (-75.4, 4.0), "HCP-I": (-102.2, 8.7)},
    "Reacher-v51": {"Expert": (-135.8, 4.3), "CASNET": (-95.4, 0.6), "HCP-I": (-116.5, 2.6)},
    "Reacher-v52": {"Expert": (-130.2, 1.3), "CASNET": (-95.1, 2.3), "HCP-I": (-116.3, 5.3)},
    "Cumulative": {"Expert": (-92.2, 27.2), "CASNET": (-69.0, 18.6), "HCP-I": (-83.6, 23.5)},
}

#: Table "Performance comparison: Crawler-robots domain" (average return +- std per group).
#: The paper prints HCP-I's Quadruped-v3x std as "418.6.1"; read as 418.6.
CRAWLERS: dict[str, dict[str, tuple[float, float]]] = {
    "Hexapod-v1x": {"Expert": (961.2, 66.1), "CASNET": (1003.9, 6.5), "HCP-I": (977.4, 46.9)},
    "Hexapod-v2x": {"Expert": (648.7, 435.3), "CASNET": (694.8, 298.8), "HCP-I": (543.3, 428.7)},
    "Hexapod-v3x": {"Expert": (976.6, 34.3), "CASNET": (1006.9, 6.5), "HCP-I": (1006.4, 5.6)},
    "Hexapod-v4x": {"Expert": (132.3, 199.1), "CASNET": (992.3, 19.2), "HCP-I": (458.9, 483.5)},
    "Hexapod-v5x": {"Expert": (877.4, 178.1), "CASNET": (804.9, 256.7), "HCP-I": (650.9, 437.3)},
    "Quadruped-v1x": {"Expert": (983.0, 110.2), "CASNET": (997.4, 4.4), "HCP-I": (1002.8, 7.7)},
    "Quadruped-v2x": {"Expert": (417.8, 495.5), "CASNET": (660.3, 247.1),
                      "HCP-I": (599.4, 447.9)},
    "Quadruped-v3x": {"Expert": (287.6, 371.2), "CASNET": (723.2, 420.7),
                      "HCP-I": (693.4, 418.6)},
    "Quadruped-v4x": {"Expert": (990.2, 34.9), "CASNET": (1000.4, 3.7), "HCP-I": (1007.0, 16.5)},
    "Quadruped-v5x": {"Expert": (807.7, 281.9), "CASNET": (843.2, 203.0),
                      "HCP-I": (879.6, 293.4)},
    "Cumulative": {"Expert": (720.1, 399.0), "CASNET": (860.5, 250.8), "HCP-I": (774.0, 388.8)},
}

#: Table "Performance comparison: Manipulator domain" (success ratio +- std per DOF group).
MANIPULATORS: dict[str, dict[str, tuple[float, float]]] = {
    "Manipulator-v5x": {"Expert": (0.91, 0.14), "CASNET": (0.84, 0.22), "HCP-I": (0.76, 0.20)},
    "Manipulator-v6x": {"Expert": (0.79, 0.17), "CASNET": (0.83, 0.18), "HCP-I": (0.73, 0.20)},
    "Manipulator-v7x": {"Expert": (0.76, 0.18), "CASNET": (0.67, 0.34), "HCP-I": (0.59, 0.25)},
    "Cumulative": {"Expert": (0.82, 0.18), "CASNET": (0.78, 0.27), "HCP-I": (0.70, 0.23)},
}

#: "The average retraining loss is 1.27% across previous environments."
RETRAINING_LOSS_PCT = 1.27
#: "Re-training ... only used 1.5% of the training data compared to training of the initial
#: CASNET policy."
RETRAINING_DATA_PCT = 1.5
