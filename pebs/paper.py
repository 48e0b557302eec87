"""The paper's reported numbers (SPEC §6), to print beside ours.

Each entry is one row of one table: the pursuer against the evader, on the paper's unseen
40-vertex polygons (Tables I-III) or its real maps (Table IV), with capture time CT and
success rate SR as the paper gives them (std where it gives one, else ``None``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    table: str  # "I" | "II" | "III" | "IV"
    pursuer: str  # our player name for the paper's pursuer ("rls", or a learned method)
    evader: str  # our evader name ("static", "greedy", "rash", "learned")
    full_visibility: bool
    capture_time: float
    success_rate: float
    capture_time_std: float | None = None
    success_rate_std: float | None = None


PAPER_ROWS: tuple[PaperRow, ...] = (
    PaperRow("I", "rls", "static", False, 0.30, 1.0, 0.2, 0.0),
    PaperRow("I", "rls", "greedy", True, 0.34, 0.99, 0.2, 0.1),
    PaperRow("I", "rls", "rash", False, 0.51, 0.68, 0.4, 0.5),
    PaperRow("I", "rls", "learned", True, 0.32, 0.99, 0.2, 0.1),
    PaperRow("I", "rls", "learned", False, 0.42, 0.90, 0.3, 0.3),
    PaperRow("I", "sac", "static", False, 0.48, 0.67),
    PaperRow("I", "sac", "greedy", True, 0.44, 0.89),
    PaperRow("I", "sac", "rash", False, 0.76, 0.33),
    PaperRow("I", "sac", "learned", True, 0.41, 0.89),
    PaperRow("I", "sac", "learned", False, 0.57, 0.67),
    PaperRow("II", "maddpg", "learned", False, 0.566, 0.62),
    PaperRow("II", "sac_mlp_lidar", "learned", False, 0.659, 0.55),
    PaperRow("II", "sac_mlp_sampling", "learned", False, 0.575, 0.67),
    PaperRow("II", "sac_cnn", "learned", False, 0.697, 0.48),
    PaperRow("II", "sac_cnn_rnn", "learned", False, 0.686, 0.48),
    PaperRow("II", "sac_pebs", "learned", False, 0.482, 0.76),
    PaperRow("III", "rls", "rash", False, 0.510, 0.68),
    PaperRow("III", "maddpg", "rash", False, 0.843, 0.20),
    PaperRow("III", "sac_mlp_lidar", "rash", False, 0.886, 0.17),
    PaperRow("III", "sac_mlp_sampling", "rash", False, 0.763, 0.33),
    PaperRow("III", "sac_cnn", "rash", False, 0.766, 0.33),
    PaperRow("III", "sac_cnn_rnn", "rash", False, 0.797, 0.27),
    PaperRow("III", "sac_pebs", "rash", False, 0.689, 0.45),
    PaperRow("III", "sac_pebs_two_step", "rash", False, 0.433, 0.72),
    PaperRow("IV", "maddpg", "rash", False, 0.661, 0.358),
    PaperRow("IV", "sac_cnn", "rash", False, 0.528, 0.538),
    PaperRow("IV", "sac_pebs", "rash", False, 0.482, 0.589),
)


PAPER_TABLES = ("I", "II", "III", "IV")


def paper_row(table: str, pursuer: str, evader: str, full_visibility: bool) -> PaperRow | None:
    """The paper's row of ``table`` for this match-up, or ``None`` where it has none."""
    for row in PAPER_ROWS:
        if (row.table, row.pursuer, row.evader, row.full_visibility) == (table, pursuer, evader, full_visibility):
            return row
    return None


def paper_cell(value: float, std: float | None) -> str:
    """``0.3 (0.2)`` as the paper prints it, or ``0.3`` where it gives no std."""
    return f"{value!r}" if std is None else f"{value!r} ({std!r})"


__all__ = ["PaperRow", "PAPER_ROWS", "PAPER_TABLES", "paper_row", "paper_cell"]
