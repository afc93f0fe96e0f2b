"""Which AUC range gives the paper's "All (AUC)" column, which lies above its High (0.3 m) one?

    python benchmarks/paper_auc_range.py

Precision and recall are shares of points within t: curves that rise with t. Each row's P and R
at the paper's Low / Medium / High (0.1 / 0.2 / 0.3 m) get a curve a (1 - exp(-(t / l)^k))
through them; its mean over a candidate range of thresholds (and F1's, from both) is compared
with the row's printed AUC. Writes benchmarks/results/paper_auc_range.md.
"""

from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"

ROWS = {  # (P, R) at 0.1, 0.2, 0.3 m and the AUC P, R, F1 the paper prints (Tables 2 and 3)
 "10: Metashape": ((73.0, 85.0, 91.2), (8.0, 15.4, 19.1), (88.7, 22.2, 35.0)),
 "10: NeusW": ((37.7, 55.4, 67.0), (26.6, 44.0, 55.0), (70.8, 61.5, 65.6)),
 "10: NeuS-Facto": ((40.1, 56.8, 68.0), (25.7, 40.8, 51.3), (72.2, 58.2, 64.2)),
 "10: Ours": ((38.6, 55.0, 66.0), (27.8, 43.5, 53.0), (70.3, 59.2, 64.1)),
 "10: + Sparse geo": ((38.9, 55.9, 67.4), (29.7, 46.6, 57.4), (71.4, 63.2, 66.9)),
 "10: + Dense geo": ((42.9, 59.5, 69.5), (33.0, 49.3, 58.3), (72.9, 63.1, 67.5)),
 "90: Metashape": ((72.9, 85.1, 90.9), (14.9, 34.1, 43.0), (88.6, 46.8, 60.0)),
 "90: NeusW": ((59.7, 73.7, 81.1), (44.7, 59.4, 66.0), (81.3, 68.6, 74.1)),
 "90: NeuS-Facto": ((64.9, 79.1, 86.4), (47.0, 61.4, 69.0), (85.0, 71.5, 77.3)),
 "90: Ours": ((60.1, 73.4, 81.1), (45.6, 59.4, 66.1), (81.5, 69.0, 74.4)),
 "90: + Dense geo": ((60.8, 73.7, 81.2), (46.6, 60.4, 67.4), (81.8, 70.1, 75.2)),
}
T = np.array([0.1, 0.2, 0.3])


def fit(values):
    """t -> the curve a (1 - exp(-(t / l)^k)) through the three values (percent) at T."""
    def curve(p, t):
        a, l, k = p
        return a * (1 - np.exp(-(t / l) ** k))
    result = least_squares(lambda p: curve(p, T) - values / 100, x0=[1.0, 0.2, 1.0], bounds=([0, 1e-3, 0.2], [1, 10, 5]))
    return lambda t: curve(result.x, t)


RANGES = {"(0, 0.3] 100 steps": np.linspace(0.003, 0.3, 100), "0.01..0.5": np.arange(0.01, 0.5, 0.01),
          "0.01..0.99 (theirs)": np.arange(0.01, 1.0, 0.01), "0.01..1.5": np.arange(0.01, 1.5, 0.01)}


def main() -> None:
    errors = {name: [] for name in RANGES}
    lines = ["| row | paper AUC P / R / F1 | " + " | ".join(RANGES) + " |", "|---|---|" + "---|" * len(RANGES)]
    for row, (p, r, auc) in ROWS.items():
        lines.append(row_line(row, p, r, auc, errors))
    lines.append("| mean abs. difference P / R / F1 | | " + " | ".join(" / ".join(f"{v:.1f}" for v in np.mean(e, axis=0)) for e in errors.values()) + " |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "paper_auc_range.md").write_text("# The paper's AUC against candidate threshold ranges\n\nRun: `python benchmarks/paper_auc_range.py`\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))


def row_line(row, p, r, auc, errors) -> str:
    """The row's curve means over each range, its differences to the printed AUC kept in errors."""
    P, R = fit(np.array(p)), fit(np.array(r))
    cells = []
    for name, t in RANGES.items():
        pp, rr = P(t), R(t)
        f = 2 * pp * rr / np.maximum(pp + rr, 1e-9)
        values = 100 * np.array([pp.mean(), rr.mean(), f.mean()])
        errors[name].append(np.abs(values - auc))
        cells.append(" / ".join(f"{v:.1f}" for v in values))
    return f"| {row} | {' / '.join(map(str, auc))} | " + " | ".join(cells) + " |"


if __name__ == "__main__":
    main()
