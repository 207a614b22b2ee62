"""``hjbplan figure2`` and ``hjbplan convergence``: the paper's experiments."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ._common import (
    EXIT_OK,
    _info,
    _json_bytes,
    check_out_folder,
    count,
    discount,
    figure_bytes,
    outputs,
)


def _write_folder(args, out: Path, files: dict[str, object]) -> None:
    """The experiment's files, created in ``out`` (made if missing) and committed together."""
    out.mkdir(parents=True, exist_ok=True)
    with outputs(args, [(str(out / n), "--out", "data") for n in files]) as outs:
        for n, data in files.items():
            path = str(out / n)
            outs.write(path, figure_bytes(data, path) if n.endswith(".png") else _json_bytes(data))
        outs.commit()


def cmd_figure2(args) -> int:
    from ..experiments.figure2 import figure2
    from ..plotting import plot_figure2

    out = check_out_folder(args.out)  # before the experiment runs
    t0 = time.perf_counter()
    fig2 = figure2(gamma=args.gamma, control=args.control, stride=args.stride)
    table = fig2.table()
    doc = {"map": "paper-maze", "gamma": fig2.gamma, "control": args.control,
           "starts": int(len(fig2.starts)), "goal_names": {str(k): v for k, v in fig2.goal_names.items()},
           "panels": table}
    _write_folder(args, out, {"figure2.png": plot_figure2(fig2), "figure2.json": doc})
    keys = list(table[0]["counts"])
    print(f"{'panel':>12} " + " ".join(f"{k:>10}" for k in keys))
    for p, row in zip(fig2.panels, table, strict=True):
        print(f"{p.title:>12} " + " ".join(f"{row['counts'][k]:>10d}" for k in keys))
    _info(args, f"{len(fig2.starts)} starts, γ = {fig2.gamma:g}; wrote {out / 'figure2.png'} and "
                f"{out / 'figure2.json'} in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def cmd_convergence(args) -> int:
    from ..experiments.convergence import refinement_study, sigma_sweep
    from ..experiments.paper_maze import paper_maze
    from ..plotting import plot_convergence

    out = check_out_folder(args.out)  # before the experiment runs
    t0 = time.perf_counter()
    sigmas = np.logspace(2, 8, 13)
    sweep = sigma_sweep(paper_maze(), sigmas, gamma=args.gamma, control=args.control)
    Ms = (16, 32) if args.quick else (16, 32, 64, 128)
    study = refinement_study(Ms, gamma=args.gamma, control=args.control)
    print(f"Theorem 3.2 on paper-maze (γ = {args.gamma:g}, control = {args.control})")
    print(f"{'sigma':>10} {'max|J-Phi|':>14} {'H1 distance':>14} {'sigma^2*max':>14}")
    for s, m, h, c in zip(sweep.sigmas, sweep.max_dev, sweep.h1_dev, sweep.constant, strict=True):
        print(f"{s:>10.3g} {m:>14.6e} {h:>14.6e} {c:>14.8f}")
    print(f"fitted slope: max {sweep.slope_max:.4f}, H1 {sweep.slope_h1:.4f}; "
          f"constant sigma^2*max|J-Phi| -> {sweep.constant[-1]:.8f}")
    print()
    print("Theorem 3.1 on the unit square (goal disc, one wall): H1 distance ||J_sigma^delta - Phi^delta||")
    print(f"{'delta':>8} " + " ".join(f"{'s=' + format(s, 'g'):>11}" for s in study.sigmas)
          + "  slope(large s)")
    for i, M in enumerate(study.Ms):
        print(f"{'1/' + str(M):>8} " + " ".join(f"{v:>11.4e}" for v in study.h1_dev[i])
              + f"  {study.slope_sigma_h1[i]:.4f}")
    print("delta-convergence of J_sigma^delta (L2 norm of J^delta - J^(delta/2) on coarse nodes):")
    for i in range(len(study.Ms) - 1):
        print(f"{'1/' + str(study.Ms[i]):>8} " + " ".join(f"{v:>11.4e}" for v in study.successive[i]))
    doc = {
        "theorem_3_2": {"map": "paper-maze", "gamma": args.gamma, "sigmas": sweep.sigmas.tolist(),
                        "max_dev": sweep.max_dev.tolist(), "h1_dev": sweep.h1_dev.tolist(),
                        "slope_max": sweep.slope_max, "slope_h1": sweep.slope_h1,
                        "sigma2_max_dev": sweep.constant.tolist()},
        "theorem_3_1": {"domain": "unit square", "Ms": list(study.Ms), "sigmas": study.sigmas.tolist(),
                        "max_dev": study.max_dev.tolist(), "h1_dev": study.h1_dev.tolist(),
                        "successive_l2": study.successive.tolist(),
                        "slope_sigma_h1": study.slope_sigma_h1.tolist()},
    }
    _write_folder(args, out, {"convergence.png": plot_convergence(sweep, study), "convergence.json": doc})
    _info(args, f"wrote {out / 'convergence.png'} and {out / 'convergence.json'} in "
                f"{time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def register(sub, quiet, epilog: str) -> None:

    for name, func, helptext in (("figure2", cmd_figure2, "reproduce the paper's Figure 2"),
                                 ("convergence", cmd_convergence, "Theorems 3.1 and 3.2 as experiments")):
        p = sub.add_parser(name, parents=[quiet], help=helptext)
        p.add_argument("--out", default="out", metavar="DIR", help="output folder (default out/)")
        p.add_argument("--gamma", type=discount, default=0.95, help="discount γ in (0, 1] (default 0.95)")
        p.add_argument("--control", choices=["paper", "exact"], default="paper")
        if name == "figure2":
            p.add_argument("--stride", type=count(1, 30), default=4,
                           help="start spacing in cells, 1..30 on the 60-cell maze (default 4)")
        else:
            p.add_argument("--quick", action="store_true", help="fewer refinement levels")
        p.set_defaults(func=func)
