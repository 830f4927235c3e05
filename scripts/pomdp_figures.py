"""The learned crossing POMDP in two figures (docs/policies.md, "pomdp"):

- ``pomdp_observation_model.png``: what the learned observation model says against distance to the crosswalk, for
  each crossing event C (nobody, somebody about to step on, somebody on it): how often the car sees somebody on the
  crosswalk or near its kerb, and the unobservable count's distribution (its mean bin and the 10-90 % range), with
  the uniform model of the study for comparison;
- ``pomdp_belief.png``: the policy's belief that somebody is on the crosswalk or about to step on, P(C >= 1), with
  the speed and what the car sees, over time in the study's hidden and exposed scenes (QMDP and FIB).

    python scripts/pomdp_figures.py --out docs/figures
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def observation_figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from occ_cosim.viz.plots import save_fig
    from policies.crossing_pomdp import N_C, N_SEEN
    from policies.learned import load_observation

    m = load_observation()
    nb = m.n_count_bins
    p = m.p_obs.reshape(len(m.x_edges_m) - 1, N_C, N_SEEN, nb)
    x = 0.5 * (m.x_edges_m[:-1] + m.x_edges_m[1:])
    names = ("C = 0: nobody", "C = 1: about to step on", "C = 2: on the crosswalk")
    colors = ("tab:green", "tab:orange", "tab:red")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for c in range(N_C):
        axes[0].plot(x, p[:, c, 2].sum(axis=-1), color=colors[c], label=names[c])
        axes[1].plot(x, p[:, c, 1].sum(axis=-1), color=colors[c], label=names[c])
        counts = p[:, c].sum(axis=1)                                      # P(count bin | x, C)
        cdf = np.cumsum(counts, axis=1)
        mean = (counts * (np.arange(nb) + 0.5)).sum(axis=1) * m.count_max / nb
        lo = (np.argmax(cdf >= 0.1, axis=1) + 0.5) * m.count_max / nb
        hi = (np.argmax(cdf >= 0.9, axis=1) + 0.5) * m.count_max / nb
        axes[2].plot(x, mean, color=colors[c], label=names[c])
        axes[2].fill_between(x, lo, hi, color=colors[c], alpha=0.15)
    uniform = 1.0 / N_SEEN
    for ax in axes[:2]:
        ax.axhline(uniform, color="grey", ls=":", label="uniform (the study's kind of model)")
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_title("P(sees somebody on the crosswalk | X, C)")
    axes[1].set_title("P(sees somebody near its kerb | X, C)")
    axes[2].set_title(f"the {m.count} unobservable count | X, C: mean, 10-90 %")
    axes[2].set_ylabel("tiles")
    for ax in axes:
        ax.set_xlabel("front bumper to the crosswalk's near edge, X (m)")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle("The learned observation model (occ-cosim learn: 800 occluded episodes, seed 7000000)")
    fig.tight_layout()
    save_fig(fig, path)


def belief_figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from occ_cosim.sim.episode import LoopConfig
    from occ_cosim.viz.plots import save_fig
    from occ_cosim.evaluation.runner import simulate
    from occ_cosim.world.scenario import make_scenario

    fig, axes = plt.subplots(2, 2, figsize=(13, 6.5), sharex=True)
    for j, scene in enumerate(("hidden", "exposed")):
        for spec, ls in (("pomdp", "-"), ("pomdp:solver=fib", "--")):
            res, m = simulate(make_scenario(scene), spec, LoopConfig(duration_s=15.0))
            log = res.log
            t = np.asarray(log["t_s"])
            axes[0, j].plot(t, log["p_crossing"], ls=ls, color="tab:red", label=f"{spec}: P(C >= 1)")
            axes[1, j].plot(t, log["Ux_mps"], ls=ls, color="tab:blue", label=f"{spec}: speed")
            seen = np.asarray(log["ped_detected"]) > 0.5
            if seen.any() and ls == "-":
                axes[0, j].fill_between(t, 0, 1, where=seen, color="tab:green", alpha=0.15,
                                        label="a pedestrian on the crosswalk in sight")
        axes[0, j].set_title(f"{scene} scene")
        axes[0, j].set_ylim(-0.02, 1.02)
        axes[1, j].set_xlabel("t (s)")
        axes[1, j].set_ylabel("m/s")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle("The pomdp policy's belief in a crossing pedestrian")
    fig.tight_layout()
    save_fig(fig, path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory for the two figures")
    args = ap.parse_args()
    out = Path(args.out)
    from occ_cosim.core.atomic import check_can_make

    try:
        check_can_make(out, ValueError, "--out", folder=True)
    except ValueError as exc:
        ap.error(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    observation_figure(out / "pomdp_observation_model.png")
    belief_figure(out / "pomdp_belief.png")
    print(f"wrote {out / 'pomdp_observation_model.png'} and {out / 'pomdp_belief.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
