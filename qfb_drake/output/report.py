"""Report pages: one HTML page per run and per experiment that ties the results together.

:func:`write_run_report` writes a run's page (``index.html`` by default) beside its files: the
status line, the health summary (a :class:`qfb_drake.run.health.RunHealth`, when the run has one),
the replay (an iframe on ``<stem>_replay.html``), a table of final and peak values, the PNG
figures and the configuration as YAML. :func:`write_experiment_report` writes an experiment's
page from its tables, figures and replays. Both pages are self-contained HTML with relative
links to the files in the same folder: no script, font, style sheet or image from the network,
so they open offline (the replay page carries meshcat's JavaScript itself).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import yaml

STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th { background: #eee; } td.name, th.name { text-align: left; }
.ok { color: #186a1e; } .warn { color: #9a5b00; } .fail { color: #b00020; }
iframe.replay { width: 100%; height: 560px; border: 1px solid #999; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
"""


def _page(title: str, body: list[str]) -> str:
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
            f"<h1>{html.escape(title)}</h1>\n" + "\n".join(body) + "\n</body>\n</html>\n")


def _cell(value, spec: str = ".4g") -> str:
    from qfb_drake.output.analysis import format_value

    return html.escape(format_value(value, spec))


def html_table(rows: list[dict], formats: dict | None = None) -> str:
    """An HTML table of ``rows`` (dicts with the same keys); numbers by ``formats`` or .4g."""
    if not rows:
        return "<p>(no rows)</p>"
    formats = formats or {}
    names = list(rows[0])
    head = "".join(f"<th>{html.escape(str(n))}</th>" for n in names)
    body = []
    for row in rows:
        cells = []
        for n in names:
            value = row.get(n, "")
            kind = " class=\"name\"" if isinstance(value, str) else ""
            cells.append(f"<td{kind}>{_cell(value, formats.get(n, '.4g'))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table>\n<tr>{head}</tr>\n" + "\n".join(body) + "\n</table>"


def _relative(folder: Path, path) -> str:
    path = Path(path)
    try:
        return path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        raise ValueError(f"report file {path} is not inside the report folder {folder}") from None


def _figures(folder: Path, figures) -> list[str]:
    out = []
    for figure in figures:
        name = _relative(folder, figure)
        out.append(f"<figure><img src=\"{html.escape(name)}\" alt=\"{html.escape(name)}\">"
                   f"<figcaption>{html.escape(name)}</figcaption></figure>")
    return out


def _replay(folder: Path, replay) -> str:
    name = html.escape(_relative(folder, replay))
    return (f"<iframe class=\"replay\" src=\"{name}\" title=\"meshcat replay\"></iframe>\n"
            f"<p><a href=\"{name}\">open the replay on its own page</a> (meshcat: the time "
            "slider is under Open Controls &rarr; Animations)</p>")


# ----------------------------------------------------------------------------- a run


def _norms(result, prefix: str) -> np.ndarray:
    return np.linalg.norm(result.vectors(prefix), axis=1)


def run_summary(result) -> list[dict]:
    """Rows (quantity, final, peak, unit) of a run's main signals."""
    if len(result.t) == 0:
        return []
    rows = [
        ("‖δq‖ (eq. 27)", result["dq_norm"], ""),
        ("error angle φ", np.degrees(result["phi"]), "deg"),
        ("‖e_p‖ (eq. 2)", 1e3 * _norms(result, "e_p"), "mm"),
    ]
    for name in ("roll_err", "pitch_err", "yaw_err"):
        rows.append((name.replace("_err", " error"), np.degrees(result[name]), "deg"))
    health = getattr(result, "health", None)
    kinds = dict(zip(health.joint_names, health.joint_kinds)) if health is not None else {}
    for kind, unit in (("revolute", "rad/s"), ("prismatic", "m/s")):  # units by joint type
        names = [n for n in result.joint_names if kinds.get(n, "revolute") == kind]
        if names:
            label = "max |θ̇_i|" + (" (prismatic)" if kind == "prismatic" else "")
            rows.append((label, np.max(np.abs(np.stack([result[f"v_{n}"] for n in names], axis=1)),
                                       axis=1), unit))
    out = []
    for label, values, unit in rows:
        k = int(np.argmax(np.abs(values)))
        out.append({"quantity": label, "final": float(values[-1]), "peak |·|": float(abs(values[k])),
                    "at t (s)": float(result.t[k]), "unit": unit})
    return out


def status_class(health, completed: bool) -> str:
    """The colour of a run's status: the health verdict (``ok`` only for a completed run that
    broke no rule, ``warn`` for one that did, ``fail`` for a stopped run)."""
    if health is None:
        return "ok" if completed else "fail"
    status = str(health.status)
    return "ok" if status == "completed" else "warn" if status.startswith("completed") else "fail"


def _health_section(health) -> list[str]:
    """The health record: its summary line (coloured by status), its warnings, its columns."""
    if health is None:
        return ["<h2>Health</h2>\n<p>No health record for this run.</p>"]
    record = dict(health.to_dict())
    body = ["<h2>Health</h2>", f"<p class=\"{status_class(health, True)}\"><b>"
            f"{html.escape(health.summary_line())}</b></p>"]
    warnings = record.get("warnings", "[]")
    try:
        warnings = json.loads(warnings) if isinstance(warnings, str) else list(warnings)
    except ValueError:
        warnings = [warnings]
    if warnings:
        body.append("<ul>" + "".join(f"<li class=\"warn\">{html.escape(str(w))}</li>"
                                     for w in warnings) + "</ul>")
    rows = [{"field": k, "value": v if isinstance(v, (int, float, bool)) else str(v)}
            for k, v in record.items() if k not in ("status", "warnings")]
    body.append("<details><summary>every field of the record</summary>"
                + html_table(rows) + "</details>")
    return body


def as_written(data):
    """A configuration's plain data as a user writes it: without the loader's ``_tag`` keys
    (Drake's YAML marks a ``q0`` mapping ``!dict``; :func:`qfb_drake.run.config.from_dict`
    reads the untagged mapping back the same)."""
    if isinstance(data, dict):
        return {k: as_written(v) for k, v in data.items() if k != "_tag"}
    if isinstance(data, list):
        return [as_written(v) for v in data]
    return data


def write_run_report(folder, result, stem: str, title: str, files: dict | None = None,
                     health=None, page: str = "index.html") -> Path:
    """Write the run's report page ``folder/page`` and return its path.

    ``files``: the run's files by kind (``png``, ``html`` = the replay, ``yaml``, ``csv``,
    ``npz``; others are listed); default: those named ``<stem>.*`` in ``folder``.
    ``health``: a ``RunHealth`` (``summary_line()``, ``to_dict()``), default ``result.health``
    when the result has one.
    """
    from qfb_drake.run.config import to_dict

    folder = Path(folder)
    if files is None:
        files = {p.suffix[1:]: p for p in folder.glob(f"{stem}.*")}
        replay = folder / f"{stem}_replay.html"
        if replay.exists():
            files["html"] = replay
    if health is None:
        health = getattr(result, "health", None)
    verdict = health.status if health is not None else result.message
    body = [f"<p class=\"{status_class(health, result.completed)}\"><b>{html.escape(verdict)}</b>; "
            f"simulated {result.simulated_time:.6g} s in {result.wall_time:.3g} s wall.</p>"]
    body += _health_section(health)
    if files.get("html") is not None:
        body += ["<h2>Replay</h2>", _replay(folder, files["html"])]
    body += ["<h2>Final and peak values</h2>", html_table(run_summary(result))]
    figures = [p for k, p in files.items() if Path(p).suffix == ".png"]
    if figures:
        body += ["<h2>Figures</h2>"] + _figures(folder, figures)
    body += ["<h2>Configuration</h2>",
             "<pre>" + html.escape(yaml.safe_dump(as_written(to_dict(result.config)), sort_keys=False,
                                                  allow_unicode=True)) + "</pre>"]
    listed = [f"<li><a href=\"{html.escape(_relative(folder, p))}\">{html.escape(Path(p).name)}</a>"
              f" ({html.escape(kind)})</li>" for kind, p in files.items()]
    body += ["<h2>Files</h2>", "<ul>" + "".join(listed) + "</ul>"]
    path = folder / page
    path.write_text(_page(title, body))
    return path


# ----------------------------------------------------------------------------- an experiment


def write_experiment_report(folder, title: str, tables: dict, figures=(), replays=(),
                            text: str = "", links=(), formats: dict | None = None,
                            page: str = "index.html") -> Path:
    """Write an experiment's page ``folder/page``: ``text`` (plain paragraphs), the ``tables``
    (``{heading: rows}``, rows as dicts), the ``figures`` (PNG paths in ``folder``), the
    ``replays`` (meshcat pages in ``folder``, each in an iframe) and ``links`` (other pages in
    ``folder``, e.g. each run's report). Returns the page's path."""
    folder = Path(folder)
    body = [f"<p>{html.escape(p)}</p>" for p in text.split("\n\n") if p.strip()]
    for heading, rows in tables.items():
        body += [f"<h2>{html.escape(heading)}</h2>", html_table(rows, formats)]
    if figures:
        body += ["<h2>Figures</h2>"] + _figures(folder, figures)
    for replay in replays:
        body += [f"<h2>Replay: {html.escape(Path(replay).stem)}</h2>", _replay(folder, replay)]
    if links:
        body += ["<h2>Runs</h2>", "<ul>" + "".join(
            f"<li><a href=\"{html.escape(_relative(folder, p))}\">{html.escape(Path(p).name)}</a></li>"
            for p in links) + "</ul>"]
    path = folder / page
    path.write_text(_page(title, body))
    return path
