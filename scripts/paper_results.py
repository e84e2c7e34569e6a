"""The paper's own final test returns (after 2M steps, average over 5 seeds of 10 test episodes
each), typed in from "SARC: Soft Actor Retrospective Critic": Table 1 (DeepMind Control Suite)
and Appendix A, Table 2 (PyBullet). The paper gives no standard deviations. BOLD is what the
paper prints in bold ("outperforms or is at par")."""

TABLE1 = {  # task: {algorithm: average test return}
    "walker-stand": {"td3": 959.48, "ddpg": 716.99, "sac": 697.33, "sarc": 970.8},
    "walker-walk":  {"td3": 797.87, "ddpg": 770.08, "sac": 886.28, "sarc": 961.67},
    "finger-spin":  {"td3": 827.02, "ddpg": 179.3,  "sac": 315.28, "sarc": 970.94},
    "cheetah-run":  {"td3": 789.31, "ddpg": 500.52, "sac": 8.22,   "sarc": 382.69},
    "reacher-easy": {"td3": 799.62, "ddpg": 913.92, "sac": 978.52, "sarc": 978.32},
    "reacher-hard": {"td3": 771.06, "ddpg": 497.4,  "sac": 973.08, "sarc": 970.02},
}
APPENDIX_A = {  # the paper's rows Ant, Half Cheetah, Hopper, Reacher, Walked-2D [sic]
    "AntBulletEnv-v0":         {"sac": 1581.59, "sarc": 2333.26},
    "HalfCheetahBulletEnv-v0": {"sac": 1701.19, "sarc": 2734.0},
    "HopperBulletEnv-v0":      {"sac": 2497.83, "sarc": 1975.58},
    "ReacherBulletEnv-v0":     {"sac": 20.55,   "sarc": 20.05},
    "Walker2DBulletEnv-v0":    {"sac": 1093.64, "sarc": 1761.26},
}
PAPER = {**TABLE1, **APPENDIX_A}
BOLD = {
    "walker-stand": {"sarc"}, "walker-walk": {"sarc"}, "finger-spin": {"sarc"}, "cheetah-run": {"td3"},
    "reacher-easy": {"sac", "sarc"}, "reacher-hard": {"sac", "sarc"},
    "AntBulletEnv-v0": {"sarc"}, "HalfCheetahBulletEnv-v0": {"sarc"}, "HopperBulletEnv-v0": {"sac"},
    "ReacherBulletEnv-v0": {"sac", "sarc"}, "Walker2DBulletEnv-v0": {"sarc"},
}


def paper_value(env, exp):
    """The paper's number for this task (its -legacyinertia twin included: the paper's runs are on
    that physics) and exp name (plain sarc/sac/td3/ddpg only), or None."""
    return PAPER.get(env.removesuffix("-legacyinertia"), {}).get(exp)
