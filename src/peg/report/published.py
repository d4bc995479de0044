"""Published final success rates to put beside ours (PEG_FACTS section 7: read off the original
PEG paper's figure, +-0.02; the novelty number is the Novelty-Search paper's own)."""

from __future__ import annotations

# env name -> (final env step of the published curve, {method: final mean success}).
PUBLISHED: dict[str, tuple[int, dict[str, float]]] = {
    "pointmaze": (
        600_000,
        {"peg": 1.00, "mega": 0.97, "skewfit": 0.07, "lexa": 0.00, "p2e": 0.63, "novelty": 0.98},
    ),
    "walker": (750_000, {"peg": 0.91, "mega": 0.82, "skewfit": 0.88, "lexa": 0.69, "p2e": 0.91}),
    "antmaze": (1_000_000, {"peg": 0.90, "mega": 0.81, "skewfit": 0.77, "lexa": 0.00, "p2e": 0.81}),
    "stack3": (1_000_000, {"peg": 0.24, "mega": 0.02, "skewfit": 0.04, "lexa": 0.02, "p2e": 0.02}),
}
NOTES = {("pointmaze", "peg"): "0.96 at 4e5", ("stack3", "peg"): "peak 0.38"}
SOURCE = "PEG paper figure (PEG_FACTS section 7, +-0.02); novelty: the Novelty-Search paper"


def short_steps(step: int) -> str:
    """750000 -> '7.5e5'."""
    mantissa, exponent = f"{step:.3e}".split("e")
    return f"{float(mantissa):g}e{int(exponent)}"


def published(env: str, method: str) -> str | None:
    """'1.00 at 6e5 (0.96 at 4e5)' for a published (env, method), else None."""
    if env not in PUBLISHED or method not in PUBLISHED[env][1]:
        return None
    step, values = PUBLISHED[env]
    note = NOTES.get((env, method))
    text = f"{values[method]:.2f} at {short_steps(step)}"
    return f"{text} ({note})" if note else text
