"""The paper's published figures (GTX 260, CUDA 2.1), for side-by-side reports."""

from __future__ import annotations

# bins, A_min denominator -> NP, MB, then AR (NL, LC, IT1, IT2, IT3) and IV (NL, LC, IT1-IT3).
_TABLE1 = {
    (64, 16): (528, 0.52, (13e3, 1.2, 2.8, 3.2, 3.5), (6e3, 1.4, 2.7, 3.0, 3.2)),
    (64, 64): (1620, 1.58, (32e3, 2.0, 3.1, 3.8, 4.4), (15e3, 2.3, 2.9, 3.3, 3.7)),
    (64, 256): (3980, 3.89, (70e3, 2.7, 3.8, 4.9, 6.1), (32e3, 3.1, 3.2, 4.1, 4.7)),
    (64, 1024): (10016, 9.78, (151e3, 5.1, 5.2, 7.7, 10.2), (63e3, 5.9, 4.2, 5.7, 7.2)),
    (256, 16): (556, 2.17, (66e3, 1.9, 3.4, 4.3, 5.2), (27e3, 2.5, 3.0, 3.4, 3.9)),
    (256, 64): (2220, 8.67, (204e3, 4.2, 5.3, 7.9, 10.5), (79e3, 5.7, 3.9, 5.1, 6.2)),
    (256, 256): (7604, 29.7, (488e3, 9.7, 10.0, 16.7, 23.5), (187e3, 13.0, 6.7, 10.1, 13.5)),
    (256, 1024): (21212, 82.9, (1090e3, 24.2, 20.9, 37.0, 53.1), (411e3, 29.8, 13.5, 22.4, 31.1)),
}

TABLE2_MS = {  # stage -> (AR, IV) ms; 256 bins, A_min 1/1024
    "oracle": (5.5, 5.5), "scan": (1.2, 1.2), "refine": (8.0, 8.0),
    "mark_used_patches": (2.9, 2.9), "compute_topology": (0.3, 0.3),
    "recode_links": (5.1, 5.1), "bin_search": (1.2, 1.2),
    "write_minimum": (None, 3.6), "mark_longer_links": (None, 0.8), "compact_links": (None, 1.2),
    "link_creation": (24.2, 29.8),
}
TABLE2_LINKS = {"ar": 1088e3, "iv": 411e3}
TABLE2_BINS, TABLE2_A_MIN = 256, 1 / 1024  # Table 2's configuration (no push-down)
TABLE2_CONFIG = "256 bins, A_min 1/1024, no push-down"
PAPER_CARD = "NVIDIA GTX 260 (CUDA 2.1), about 112 GB/s"


def paper_row(bins: int, a_min: float, method: str) -> dict[str, float] | None:
    """Table 1's figures for one configuration, or None if the paper has no such row.

    Returns keys NP, MB, NL, LC_ms, IT1_ms, IT2_ms, IT3_ms, links_per_s.
    """
    denominator = round(1.0 / a_min)
    if abs(denominator * a_min - 1.0) > 1e-9 or (bins, denominator) not in _TABLE1:
        return None
    num_patches, megabytes, ar, iv = _TABLE1[(bins, denominator)]
    nl, lc, it1, it2, it3 = ar if method == "ar" else iv
    return {"NP": num_patches, "MB": megabytes, "NL": nl, "LC_ms": lc, "IT1_ms": it1,
            "IT2_ms": it2, "IT3_ms": it3, "links_per_s": nl / (lc * 1e-3)}


def is_table2_config(bins: int, a_min: float, push_down: int = 0) -> bool:
    """Whether a configuration is the one of the paper's Table 2 (``TABLE2_CONFIG``), the only
    one its per-stage times may be set against."""
    return (int(bins) == TABLE2_BINS and int(push_down) == 0
            and abs(float(a_min) / TABLE2_A_MIN - 1.0) < 1e-9)


def table2_ms(stage: str, method: str) -> float | None:
    """Table 2's time for ``stage`` (a framework Stage value) and method, or None."""
    pair = TABLE2_MS.get(stage)
    return None if pair is None else pair[0 if method == "ar" else 1]
