"""What the paper publishes about its experiments (Sec. VI), to set our results beside.

Only Table III gives numbers; Figs. 4-8 are plots whose data the paper does not print, so for them
the report sets our computed numbers beside the claims the paper's text makes about them.
"""

from __future__ import annotations

#: The paper's names of the algorithms (and of the online behaviour row), from the presets.
from riskmarl.experiments.groups import PAPER_NAMES

#: Table III (3 UAVs, 15 devices, 6 % dataset, P_risk = lambda / 2.5, 150 epochs, 100 test
#: episodes): algorithm -> (average return / 1000, CVaR_0.15 return / 1000, violations in %).
PAPER_TABLE3: dict[str, tuple[float, float, float]] = {
    "online-dqn": (-1.5633, -1.9611, 11.83),
    "ma-dcqn": (-4.8993, -5.4930, 8.29),
    "ma-qr-dcqn": (-4.2987, -4.5743, 6.85),
    "ma-ccql": (-3.8518, -4.4695, 17.7),
    "ma-ccqr": (-1.4028, -2.1775, 8.56),
    "ma-ccqr-cvar": (-1.3641, -1.8513, 5.83),
}

#: The claims of the paper's text about each figure (Sec. VI-C), quoted in the report beside our
#: computed counterparts.
PAPER_CLAIMS: dict[str, list[str]] = {
    "fig4": [
        "MA-DIQN and MA-QR-DIQN fail to converge in the offline setting.",
        "MA-CIQL, MA-CIQR and MA-CIQR-CVaR show an increasing average return over the epochs.",
        "MA-CIQR and MA-CIQR-CVaR converge fastest, in around 30 epochs; MA-CIQL converges more slowly.",
    ],
    "fig5": [
        "MA-CIQR always achieves the best age-power trade-off (least sum-AoI and sum-power).",
        "MA-DIQN and MA-QR-DIQN give the worst performance.",
        "A large lambda makes the UAVs never serve a device: the idle point, zero power and the maximum AoI "
        "A_max = 100 per device.",
    ],
    "fig6": [
        "The risk-neutral MA-CIQR takes shortcuts through the risk region; the risk-sensitive MA-CIQR-CVaR "
        "avoids entering it.",
    ],
    "fig7": [
        "At 16 %, MA-CIQL fails to converge, while MA-CIQR and MA-CIQR-CVaR reach near-optimal performance "
        "more slowly and less stably than their centralised variants.",
        "At 6 %, a significant gap separates the independent schemes from their centralised counterparts.",
        "Centralised training does not help MA-DCQN and MA-QR-DCQN.",
    ],
    "fig8": [
        "MA-CCQR and MA-CCQR-CVaR gain significantly over their independent variants.",
        "MA-CIQL and MA-CCQL perform similarly (both poorly) in this low-data regime.",
        "MA-CIQR-CVaR has a worse average return than MA-CIQR, while MA-CCQR-CVaR is comparable to MA-CCQR.",
    ],
    "table3": [
        "MA-CCQR-CVaR has the lowest percentage of violations and the largest CVaR_0.15 return, and a slightly "
        "better average return than MA-CCQR.",
    ],
    "frontier": [
        "(This experiment is not in the paper.) The paper fixes the risk level in training: MA-CCQR-CVaR learns "
        "8 quantiles of the lowest xi = 0.15 of the return distribution and acts on their mean, the CVaR_0.15 "
        "estimate (eqs. (19), (26)); another risk level needs another model.",
        "Table III (3 UAVs): MA-CCQR-CVaR has fewer violations (5.83 %) than the risk-neutral MA-CCQR (8.56 %) "
        "and a larger CVaR_0.15 return, with a slightly better average return.",
    ],
    "ablation": [
        "(This experiment is not in the paper.) The paper's results are stated for its equations: the quantile "
        "Huber loss weighted by the predicted quantile's tau_j (eqs. (12), (17), (25)), the team reward counted "
        "once in the centralised target (eqs. (21), (26)), and one optimiser for the whole run.",
        "The published code departs from them in three ways (a loss weighted by the target's tau_j', the reward "
        "counted once per agent in the centralised quantile target, a fresh Adam optimiser per mini-batch); the "
        "paper does not say which of its numbers, e.g. Table III's, these departures produced.",
    ],
}

__all__ = ["PAPER_CLAIMS", "PAPER_NAMES", "PAPER_TABLE3"]
