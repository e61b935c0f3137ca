"""``benchcal reproduce``'s page: the paper's numbers against the model's, and the model's figures.

The comparison comes first, disagreements first; then each figure with the paper figure it reproduces.
"""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure

from pipeline import __version__
from pipeline.report.document import Document, FigureBlock, Paragraph, Section, Table

#: The paper's figure each of the model's files reproduces, and the paper's caption of it.
PAPER_FIGURES: dict[str, tuple[str, str]] = {
    "modal_open_g2_sweep.svg": ("Fig. 7", "natural frequencies and damping ratio of the open-loop system with "
                                          "different MT gears and DCT gear g1 = 5th"),
    "modal_open_g1_sweep.svg": ("Fig. 9", "natural frequencies and damping ratio of the open-loop system with "
                                          "different DCT gears and MT gear g2 = 5th"),
    "modal_closed_g2_sweep.svg": ("Fig. 11", "natural frequencies and damping ratio of the closed-loop system with "
                                             "different MT gears and DCT gear g1 = 5th"),
    "modal_closed_g1_sweep.svg": ("Fig. 13", "natural frequencies and damping ratio of the closed-loop system with "
                                             "different DCT gears and MT gear g2 = 5th"),
    "sensitivity_g1.svg": ("Fig. 18", "DR and RST FRFs with different DCT gears and MT gear g2 = 5th"),
    "sensitivity_g2.svg": ("Fig. 19", "RST and DR FRFs with different MT gears and DCT gear g1 = 5th"),
    "sensitivity_kp.svg": ("Fig. 20", "RST and DR FRFs with different proportional gains Kp (Ki = 75, Kd = 0.75, "
                                      "tF = 100, 5th/5th)"),
    "sensitivity_ki.svg": ("Fig. 21", "RST FRFs with different integral gains Ki (Kp = 1.5, Kd = 0.75, tF = 100)"),
    "sensitivity_kd.svg": ("Fig. 22", "RST and DR FRFs with different derivative gains Kd (Kp = 1.5, Ki = 75, "
                                      "tF = 100)"),
    "sensitivity_tf.svg": ("Fig. 23", "RST and DR FRFs with different filter time constants tF (Kp = 1.5, Ki = 75, "
                                      "Kd = 0.75)"),
    "fig24_step.svg": ("Fig. 24", "time response of theta6' and theta4' to a delayed step input between theta_ref' "
                                  "and T1, 5th/5th"),
}


def build_paper_document(table: list[dict[str, Any]], figures: dict[str, Figure]) -> Document:
    """The reproduction page: the comparison (disagreements first, highlighted) and the figures in paper order."""
    doc = Document(title="benchcal: the paper reproduced",
                   subtitle=f"Galvagno et al. (2022), Table 1 parameters and Table 3 gains - benchcal {__version__}")
    bad = [r for r in table if r["verdict"] != "agrees"]
    s = Section("comparison", "The paper's numbers against the model")
    s.add(Paragraph(
        f"Every quantitative statement of the paper beside the model's value: {len(bad)} of {len(table)} disagree. "
        "The model is Eq. (1) as written, with the errata of the printed matrices corrected (docs/model.md), and "
        "is not adjusted to match the paper. Where they disagree, both values are given. Disagreements come first "
        "and are highlighted."))
    from pipeline.tune.calibration import fig24_conclusion

    conclusion = fig24_conclusion(table)
    if conclusion:
        s.add(Paragraph(conclusion))
    ranked = [{**r, "passed": r["verdict"] == "agrees"} for r in sorted(table, key=lambda r: r["verdict"] == "agrees")]
    s.add(Table(["quantity", "paper", "model", "difference", "verdict"], ranked,
                caption="The paper against the model (Table 1, Table 3 gains, 5th/5th)"))
    doc.sections.append(s)
    s = Section("figures", "The paper's figures, from the model")
    order = sorted(figures, key=lambda n: int(PAPER_FIGURES.get(n, ("Fig. 99", ""))[0].split()[1]))
    for name in order:
        fig_no, claim = PAPER_FIGURES.get(name, ("", name))
        s.add(FigureBlock(figures[name], f"The model's version of the paper's {fig_no} ({claim}); file {name}."))
    doc.sections.append(s)
    return doc
