"""``occ-cosim report DIR...`` (docs/replay.md, "Batch figures"): several batch directories compared in one table
and one figure (``occ_cosim.viz.batch_figures``)."""

from __future__ import annotations

import json
from pathlib import Path

from occ_cosim.core.atomic import check_can_make, write_text
from occ_cosim.viz.batch_figures import save_figure


class ReportError(ValueError):
    pass


def _load(batch_dir: Path) -> tuple[dict, list[dict]]:
    from occ_cosim.evaluation.batch import read_rows

    for name in ("batch.json", "episodes.csv"):
        if not (batch_dir / name).is_file():
            raise ReportError(f"DIR: {batch_dir} is not a batch directory (no {name}; 'occ-cosim batch' writes one)")
    return json.loads((batch_dir / "batch.json").read_text()), read_rows(batch_dir / "episodes.csv")


def _labels(dirs: list[Path]) -> list[str]:
    """Each directory by its name, or by its path where two names are alike."""
    names = [d.name or str(d) for d in dirs]
    return [str(d) if names.count(n) > 1 else n for d, n in zip(dirs, names)]


def report(dirs: list[Path], out: Path) -> str:
    """Compare batch directories: ``out/report.md``, ``report.csv`` and ``report.png``; returns the Markdown."""
    from occ_cosim.evaluation.batch import MEANS, RATES, summarize, table_cells

    if not dirs:
        raise ReportError("DIR: name at least one batch directory")
    check_can_make(out, ReportError, folder=True)
    dirs = [Path(d) for d in dirs]
    loaded = [_load(d) for d in dirs]
    labels = _labels(dirs)
    tables = []
    for label, (manifest, rows) in zip(labels, loaded):
        t = summarize(rows)
        t.insert(0, "batch", label)
        t.insert(2, "seed", manifest.get("seed"))
        t.insert(3, "duration_s", manifest.get("duration_s"))
        tables.append(t)
    import pandas as pd

    table = pd.concat(tables, ignore_index=True)
    md = ["# Report: " + ", ".join(f"`{lab}`" for lab in labels), "",
          "Rates with Wilson 95 % intervals; means +- standard deviation over the episodes where the value exists "
          "(n). Within a batch the policies are paired by seed; between batches they are not unless the seeds and "
          "settings agree.", "",
          "| batch | scenario | seed | policy | episodes | failed | " + " | ".join(RATES) + " | "
          + " | ".join(MEANS) + " |", "|---|---|---|---|---|---|" + "---|" * (len(RATES) + len(MEANS))]
    for _, r in table.iterrows():
        md.append(f"| {r['batch']} | {r['scenario']} | {r['seed']} | {r['policy']} | {r['episodes']} | "
                  f"{r['failed']} | " + " | ".join(table_cells(r)) + " |")
    text = "\n".join(md) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "report.md", text)
    write_text(out / "report.csv", table.to_csv(index=False))
    save_figure(out / "report.png", [(lab, rows) for lab, (_, rows) in zip(labels, loaded)],
                "batches compared: " + ", ".join(labels))
    return text
