"""One self-contained static HTML page from a ``pebs-tables`` run or any ``runs/`` folder.

Everything is inside the page (images as ``data:`` URIs, no scripts or styles from the
network), so it reads offline and can be mailed. It shows, from what it finds under the
folder:

- the tables (``table_*.md`` written by ``pebs-tables``, the paper's columns included), each
  with its rows against RLS game by game where written (``games_*.md``), and the cross-play
  matrix and heatmap (``crossplay.md``, ``crossplay.png``);
- learning curves of every method with bands over its training seeds (the paper's Fig. 4):
  runs named ``<method>_seed<k>`` are one method, any other training run is its own;
- recorded games (``episode_*_strip.png``: the paper's Fig. 5, and their GIFs; of a tables
  run, Tables III and IV's, the others listed) and belief figures (``belief_*.png``);
- the provenance of every number: for each evaluation its players, seed, episodes, the
  commit of the code that evaluated it and of the checkpoints it played, and its config.

A small inline script marks ``<body data-images-loaded="N/M">`` once the page has loaded,
so a headless browser can check that every image decoded.
"""

from __future__ import annotations

import base64
import html
import json
import re
from collections import defaultdict
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from pebs.io import atomic_write_text, display_path

SEED_SUFFIX = re.compile(r"^(?P<method>.+)_seed(?P<seed>\d+)$")
CURVE_KEYS = ("pursuer/average_return", "evader/average_return", "eval/success_rate", "pursuer/loss_qvalue")
MAX_GIFS = 6  # recorded games shown as animations


def _data_uri(path: Path, palette: bool = False) -> str:
    """``path`` as a ``data:`` URI; ``palette``: a PNG re-encoded with 256 colours
    (:func:`pebs.plots.palette_png`; strips written before pebs-eval did so, and the learning
    curves' figure: one strip per evaluation in full colour kept the page above 5 MB)."""
    kind = {"png": "image/png", "gif": "image/gif", "jpg": "image/jpeg"}[path.suffix.lower().lstrip(".")]
    data = path.read_bytes()
    if palette and kind == "image/png":
        from pebs.plots import palette_png

        data = palette_png(data)
    return f"data:{kind};base64,{base64.b64encode(data).decode()}"


def figure_html(path: Path, caption: str, width: int | None = None, palette: bool = False) -> str:
    """A captioned image, inline (a ``data:`` URI), at most ``width`` pixels wide
    (``palette``: see :func:`_data_uri`)."""
    style = f' style="max-width:{width}px"' if width else ""
    return (
        f'<figure><img src="{_data_uri(path, palette)}" alt="{html.escape(caption)}"{style}>'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def markdown_table_html(text: str) -> str:
    """The pipe tables of a markdown text as HTML tables (other lines as paragraphs)."""
    out, rows = [], []

    def flush():
        if rows:
            head, *body = rows
            out.append(
                "<table><thead><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head) + "</tr></thead>"
                "<tbody>"
                + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body)
                + "</tbody></table>"
            )
            rows.clear()

    for line in text.splitlines():
        line = line.strip()
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not all(set(c) <= set("-: ") for c in cells):  # skip the |---| line
                rows.append(cells)
        else:
            flush()
            if line:
                out.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "\n".join(out)


def read_scalar_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A TorchRL CSVLogger scalar file (``step,value`` lines) -> steps, values."""
    steps, values = [], []
    for line in path.read_text().splitlines():
        parts = line.split(",")
        if len(parts) == 2:
            try:
                steps.append(float(parts[0]))
                values.append(float(parts[1]))
            except ValueError:
                continue
    return np.array(steps), np.array(values)


def find_files(root: Path, pattern: str) -> list[Path]:
    """Files under ``root`` whose name matches ``pattern`` (a glob), sorted, following
    symlinked folders (a table run may link a training that was made elsewhere), each real
    folder once."""
    import fnmatch
    import os

    found, seen = [], set()
    for folder, dirs, files in os.walk(root, followlinks=True):
        real = os.path.realpath(folder)
        if real in seen:
            dirs[:] = []
            continue
        seen.add(real)
        found += [Path(folder) / f for f in files if fnmatch.fnmatch(f, pattern)]
    return sorted(found)


def training_runs(root: Path) -> dict[str, list[Path]]:
    """Training run dirs under ``root`` (a ``progress.json`` next to ``logs/``), grouped by
    method: ``<method>_seed<k>`` dirs of one method together. Two-step stage dirs are left out
    (their run dir holds the last stage)."""
    groups: dict[str, list[Path]] = defaultdict(list)
    for progress in find_files(root, "progress.json"):
        run = progress.parent
        if "stages" in run.relative_to(root).parts or not (run / "logs").is_dir():
            continue
        match = SEED_SUFFIX.match(run.name)
        groups[match["method"] if match else str(run.relative_to(root))].append(run)
    return dict(groups)


def curves_over_seeds(groups: dict[str, list[Path]], path: Path) -> Path | None:
    """Fig. 4 over seeds: each method's mean curve (band: +- std over its seeds) per key."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(CURVE_KEYS), figsize=(5 * len(CURVE_KEYS), 3.8), squeeze=False)
    drawn = False
    for method, runs in sorted(groups.items()):
        for ax, key in zip(axes[0], CURVE_KEYS):
            series = []
            for run in runs:
                files = sorted(run.glob(f"logs/*/scalars/{key}.csv"))
                if files:
                    series.append(read_scalar_csv(files[0]))
            series = [s for s in series if len(s[0])]
            if not series:
                continue
            common = sorted(set.intersection(*(set(s[0].tolist()) for s in series)))
            if not common:
                continue
            stacked = np.stack([np.interp(common, s[0], s[1]) for s in series])
            mean, std = stacked.mean(0), stacked.std(0)
            (line,) = ax.plot(common, mean, label=f"{method} ({len(series)} seed{'s' if len(series) > 1 else ''})")
            ax.fill_between(common, mean - std, mean + std, color=line.get_color(), alpha=0.2)
            drawn = True
    if not drawn:
        plt.close(fig)
        return None
    for ax, key in zip(axes[0], CURVE_KEYS):
        ax.set_title(key)
        ax.set_xlabel("env-steps")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _checkpoint_commit(checkpoint: str | None) -> str | None:
    """The training commit of a checkpoint or an exported player (a published evaluation names
    the run dir's copy of a player: its namesake beside the results folder is read then)."""
    if not checkpoint:
        return None
    for meta_file, read in (("manifest.json", lambda m: m["metadata"]), ("player.json", lambda m: m)):
        try:
            return read(json.loads((Path(checkpoint) / meta_file).read_text())).get("commit")
        except (OSError, ValueError, KeyError):
            continue
    return None


def _published_player(root: Path, checkpoint: str | None) -> str | None:
    """``root/players/<name>`` for a player an evaluation played as ``.../players/<name>``."""
    if not checkpoint or Path(checkpoint).parent.name != "players":
        return None
    return str(Path(root) / "players" / Path(checkpoint).name)


def _label(root: Path, player: dict, scripted: str | None) -> str:
    """A player's label as the page shows it: the run dir's path of a player the results folder
    publishes replaced by its path there (``players/<name>``), which a reader of the clone has."""
    label, checkpoint = player.get("label", scripted), player.get("checkpoint")
    published = _published_player(root, checkpoint)
    if label and published and Path(published).is_dir():
        label = str(label).replace(checkpoint, str(Path(published).relative_to(root)))
    return str(label)


def provenance_html(root: Path) -> str:
    """One line per evaluation: players, seed, episodes, commits, config (collapsed)."""
    items = []
    for result_file in find_files(root, "eval.json"):
        try:
            result = json.loads(result_file.read_text())
        except (OSError, ValueError):
            items.append(f"<li>{html.escape(str(result_file.relative_to(root)))}: unreadable (re-evaluate)</li>")
            continue
        players = result.get("players", {})
        labels = {a: _label(root, players.get(a, {}), result.get(a)) for a in ("pursuer", "evader")}
        commits = {
            a: _checkpoint_commit(players.get(a, {}).get("checkpoint"))
            or _checkpoint_commit(_published_player(root, players.get(a, {}).get("checkpoint")))
            for a in ("pursuer", "evader")
        }
        trained = ", ".join(f"{a} trained at {c}" for a, c in commits.items() if c) or "scripted players"
        config = html.escape(json.dumps(result.get("config", {}), indent=1))
        items.append(
            f"<li><code>{html.escape(str(result_file.parent.relative_to(root)))}</code>: "
            f"{html.escape(str(labels['pursuer']))} vs {html.escape(str(labels['evader']))}, "
            f"SR {result.get('success_rate', float('nan')):.3f}, CT {result.get('capture_time', float('nan')):.3f}, "
            f"{result.get('episodes')} episodes, eval seed {result.get('seed')}, evaluated at commit "
            f"<code>{html.escape(str(result.get('commit')))}</code>; {html.escape(trained)}"
            f"<details><summary>config</summary><pre>{config}</pre></details></li>"
        )
    return "<ul class=provenance>" + "\n".join(items) + "</ul>" if items else "<p>No evaluations found.</p>"


STYLE = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1400px;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:13px}th,td{border:1px solid #ccc;padding:3px 7px;text-align:left}
th{background:#f0f0f0}figure{display:inline-block;margin:.5em;vertical-align:top}
figcaption{font-size:12px;color:#555;max-width:600px}img{max-width:100%}
details pre{max-height:300px;overflow:auto;background:#f8f8f8;font-size:11px}.provenance li{margin:.4em 0;font-size:13px}
"""
LOADED_SCRIPT = """<script>
window.addEventListener('load', function () {
  var images = document.images, ok = 0;
  for (var i = 0; i < images.length; i++) { if (images[i].complete && images[i].naturalWidth > 0) ok++; }
  document.body.setAttribute('data-images-loaded', ok + '/' + images.length);
});
</script>"""


def shown_strips(strips: list[Path]) -> tuple[list[Path], list[Path]]:
    """``strips`` split into those the page shows and those it lists by path: a tables run's
    games of :data:`pebs.tables.GAMES_TABLES` (the paper's Fig. 5; evaluation folders named
    ``<table>__...``) shown, the rest listed (Tables I and II: 16 more strips, 0.7 MB of page);
    every strip shown when none is of those."""
    from pebs.tables import GAMES_TABLES  # here: pebs.tables imports torch (1.3 s), the page needs none

    prefixes = tuple(f"{table}__" for table in GAMES_TABLES)
    shown = [p for p in strips if p.parent.name.startswith(prefixes)]
    if not shown:
        return strips, []
    return shown, [p for p in strips if p not in shown]


def build_report(root: Path, out: Path | None = None) -> Path:
    """Write the report of ``root`` (default ``root/report.html``); returns its path."""
    root = Path(root).resolve()
    if not root.is_dir():
        raise FileNotFoundError(f"'{root}' is not a directory; give a pebs-tables run dir or a runs/ folder.")
    out = Path(out) if out else root / "report.html"
    sections = []
    tables = find_files(root, "table_*.md")
    if tables:
        parts = []
        for table in tables:
            name = table.stem.replace("table_", "Table ")
            parts.append(
                f"<h3>{html.escape(name)} <small>({html.escape(str(table.relative_to(root)))})</small></h3>"
                + markdown_table_html(table.read_text())
            )
            # its rows against RLS game by game (pebs.tables.games_records), where written
            games = table.with_name(table.name.replace("table_", "games_"))
            if games.is_file():
                parts.append(
                    f"<h4>{html.escape(name)}, game by game <small>({html.escape(str(games.relative_to(root)))})</small></h4>"
                    + markdown_table_html(games.read_text())
                )
        sections.append("<h2>Tables</h2>" + "\n".join(parts))
    crossplay = find_files(root, "crossplay.md")
    if crossplay:
        parts = [markdown_table_html(c.read_text()) for c in crossplay]
        parts += [
            figure_html(p, f"cross-play success rates ({p.relative_to(root)})", 900)
            for p in find_files(root, "crossplay.png")
        ]
        sections.append("<h2>Cross-play</h2>" + "\n".join(parts))
    groups = training_runs(root)
    if groups:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            figure = curves_over_seeds(groups, Path(tmp) / "curves.png")
            curves = (
                figure_html(
                    figure, "learning curves: mean over training seeds, band ± std (the paper's Fig. 4)", palette=True
                )
                if figure
                else "<p>No logged scalars yet.</p>"
            )
        listing = "".join(
            f"<li>{html.escape(m)}: {', '.join(html.escape(str(r.relative_to(root))) for r in runs)}</li>"
            for m, runs in sorted(groups.items())
        )
        sections.append(f"<h2>Training</h2>{curves}<ul>{listing}</ul>")
    strips, listed = shown_strips(find_files(root, "episode_*_strip.png"))
    gifs = find_files(root, "episode_*.gif")[:MAX_GIFS]
    if strips or gifs:
        figures = [figure_html(p, f"recorded game ({p.parent.relative_to(root)})", 900, palette=True) for p in strips]
        figures += [figure_html(p, f"animation ({p.parent.relative_to(root)})", 320) for p in gifs]
        if listed:
            names = ", ".join(f"<code>{html.escape(str(p.relative_to(root)))}</code>" for p in listed)
            figures.append(f"<p>The other tables' recorded games: {names}.</p>")
        sections.append("<h2>Recorded games (the paper's Fig. 5)</h2>" + "\n".join(figures))
    beliefs = [p for p in find_files(root, "belief_*.png") if "stages" not in p.relative_to(root).parts]
    if beliefs:
        sections.append(
            "<h2>Belief figures</h2>"
            + "\n".join(figure_html(p, f"{p.stem} ({p.parent.relative_to(root)})", 600) for p in beliefs)
        )
    sections.append("<h2>Where every number comes from</h2>" + provenance_html(root))
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    page = (
        f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>pebs report: {html.escape(root.name)}"
        f"</title><style>{STYLE}</style></head><body><h1>pebs report: {html.escape(root.name)}</h1>"
        f"<p>From <code>{html.escape(display_path(root))}</code>, written {stamp}.</p>"
        + "\n".join(sections)
        + LOADED_SCRIPT
        + "</body></html>"
    )
    atomic_write_text(out, page)
    return out


__all__ = [
    "build_report",
    "shown_strips",
    "figure_html",
    "markdown_table_html",
    "training_runs",
    "curves_over_seeds",
    "read_scalar_csv",
]
