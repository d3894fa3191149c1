"""Results folders: one per experiment run, with a metrics JSON (strict:
:func:`falcon_twin.jsonio.write_json`, re-exported here),
data files, plots and an ``index.html`` page (:func:`write_index`)."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from falcon_twin.jsonio import to_jsonable, write_json  # the one strict writer

__all__ = ["DEFAULT_ROOT", "results_dir", "write_json", "to_jsonable", "write_index"]

DEFAULT_ROOT = Path("results")


def results_dir(out: str | Path | None, name: str) -> Path:
    """``out`` if given, else ``results/<name>``; created if missing."""
    path = Path(out) if out is not None else DEFAULT_ROOT / name
    path.mkdir(parents=True, exist_ok=True)
    return path


_PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>
body{{font-family:sans-serif;margin:1.5em;max-width:90em;color:#222}}
table{{border-collapse:collapse;margin:0.5em 0 1.2em}}
td,th{{border:1px solid #bbb;padding:2px 8px;text-align:left;vertical-align:top}}
th{{background:#f0f0f0}} td.num{{text-align:right;font-variant-numeric:tabular-nums}}
tr.failed td{{background:#fde4e4}} .failed{{color:#b00;font-weight:bold}}
figure{{margin:1em 0}} figure img{{max-width:100%;border:1px solid #ddd}}
code{{background:#f4f4f4}} .wide{{overflow-x:auto}}
</style></head><body>
<h1>{title}</h1>
<p>{status}folder <code>{folder}</code>{metrics_link}{files}</p>
{tables}
<h2>Plots</h2>
{plots}
</body></html>
"""


def _cell(value) -> str:
    if isinstance(value, float):
        return f'<td class="num">{value:.4g}</td>'
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        return f'<td class="num">{value}</td>'
    if isinstance(value, dict):  # a small dict inline: {"x": 1, "y": 2} -> x 1, y 2
        inner = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                          for k, v in value.items())
        return f"<td>{html.escape(inner)}</td>"
    if isinstance(value, list | tuple):
        text = ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in value)
        return f"<td>{html.escape(text)}</td>"
    if value is None:
        return "<td></td>"
    text = html.escape(str(value))
    cls = ' class="failed"' if str(value).upper() == "FAILED" else ""
    return f"<td{cls}>{text}</td>"


def _flat(row: dict, prefix: str = "", depth: int = 0) -> dict:
    """Nested dicts to ``a.b`` columns (two levels; deeper small dicts stay one cell, larger
    ones and long lists are left to ``metrics.json``)."""
    out = {}
    for k, v in row.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and depth < 1 and not _small(v):
            out.update(_flat(v, key + ".", depth + 1))
        elif isinstance(v, list | tuple) and (
                len(v) > 4 or not all(isinstance(e, int | float | str) for e in v)):
            continue  # series and records: not a table cell (metrics.json has them)
        elif isinstance(v, dict) and not _small(v):
            continue  # deeper structures: metrics.json has them
        else:
            out[key] = v
    return out


def _small(d: dict) -> bool:
    return len(d) <= 4 and all(isinstance(v, int | float | str | None) for v in d.values())


def _table(name: str, rows: list[dict]) -> str:
    flat = [_flat(to_jsonable(r)) for r in rows]
    cols: list[str] = []
    for r in flat:
        cols += [c for c in r if c not in cols]
    if len(cols) > 14 and len(flat) <= 8:  # few wide records: one column per record
        failed = [str(r.get("status", "")).lower() == "failed" for r in flat]
        body = ""
        for c in cols:
            cells = "".join(_cell("FAILED" if c == "status" and bad else r.get(c))
                            for r, bad in zip(flat, failed, strict=True))
            body += f"<tr><th>{html.escape(c)}</th>{cells}</tr>\n"
        return f"<h2>{html.escape(name)}</h2>\n<div class=wide><table>{body}</table></div>"
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = ""
    for r in flat:
        failed = str(r.get("status", "")).lower() == "failed"
        cells = "".join(_cell("FAILED" if c == "status" and failed else r.get(c)) for c in cols)
        cls = ' class="failed"' if failed else ""
        body += f"<tr{cls}>{cells}</tr>\n"
    return (f"<h2>{html.escape(name)}</h2>\n<div class=wide><table><tr>{head}</tr>\n{body}"
            "</table></div>")


def write_index(folder: str | Path, *, title: str, metrics: dict | None = None,
                tables: dict | None = None, plots: list[str] | None = None,
                links: list[str] | None = None) -> Path:
    """``folder/index.html``: one page gathering an experiment's results. A table of the
    top-level scalars of ``metrics`` (status first, failed in red), then one table per entry of
    ``tables`` (name -> list of row dicts, e.g. one per case; nested dicts become ``a.b``
    columns, a row with ``status: "failed"`` is drawn red), then every plot: ``plots``
    (file names inside ``folder``) or, by default, every ``*.png`` in it, each with its name.
    The other files of the folder (data, run logs) are linked, and ``links`` (paths relative
    to ``folder``, e.g. reports in sub-folders). Returns the page's path."""
    folder = Path(folder)
    metrics = to_jsonable(metrics or {})
    if plots is None:
        plots = sorted(p.name for p in folder.glob("*.png"))
    missing = [p for p in plots if not (folder / p).is_file()]
    if missing:
        raise ValueError(f"plots not in {folder}: {', '.join(missing)}")
    scalars = {k: v for k, v in metrics.items()
               if isinstance(v, str | int | float | bool) or v is None
               or (isinstance(v, dict) and _small(v))}
    scalars = dict(sorted(scalars.items(), key=lambda kv: kv[0] != "status"))  # status first
    parts = []
    if scalars:
        rows = "".join(f"<tr><th>{html.escape(str(k))}</th>{_cell(v)}</tr>"
                       for k, v in scalars.items() if k != "folder")
        parts.append(f"<h2>Summary</h2>\n<table>{rows}</table>")
    for name, rows in (tables or {}).items():
        if rows:
            parts.append(_table(name, list(rows)))
    figs = "\n".join(
        f'<figure><img src="{html.escape(p)}" alt="{html.escape(p)}">'
        f"<figcaption><code>{html.escape(p)}</code></figcaption></figure>" for p in plots)
    others = sorted(p.name for p in folder.iterdir()
                    if p.is_file() and p.suffix not in (".png", ".html")
                    and p.name != "metrics.json") + list(links or [])
    files = ("; data: " + ", ".join(f'<a href="{html.escape(n)}">{html.escape(n)}</a>'
                                    for n in others)) if others else ""
    status = metrics.get("status")
    badge = "" if status is None else (
        '<span class="failed">FAILED</span>; ' if status == "failed" else f"status {status}; ")
    metrics_link = ('; metrics in <a href="metrics.json">metrics.json</a>'
                    if (folder / "metrics.json").is_file() else "")
    page = _PAGE.format(title=html.escape(title), status=badge, metrics_link=metrics_link,
                        folder=html.escape(str(folder)), files=files,
                        tables="\n".join(parts), plots=figs or "<p>(no plots)</p>")
    path = folder / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
