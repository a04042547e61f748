"""An in-map hold backed by each frame's own evidence, for ``bench_place_folds.py``.

The hysteresis candidate ``place_stress.held`` keeps a locked run "in the map" below
``min_score`` and so takes most refused right answers on Nordland, but through 40 spliced
frames of elsewhere it stays in the map too: the filter's motion model alone holds it.
Here the hold is kept only while the current frame itself backs the held node
(``topo_nav.mapping.hold.frame_backing``): the node's difference stands out of the frame's row
by ``standout`` standard deviations, no node within ``exclude`` of it matches the frame
better by more than ``near`` of them, and the node is not the route's last.

Chosen on the choosing part alone (folds 1-4, their real negatives and their runs that
leave the map), over :data:`STANDOUTS` x :data:`NEARS`: the most right answers in the
map on the choosing folds such that no real negative is accepted (each choosing fold and
the whole choosing part: a map of its first half, its second half's winter views), no
wrong answer is in the map past the map's end, and the splices put no more wrong answers
in the map than the filter without the hold does; ties go to the stricter setting. Then reported on
the report part, whose figures decide adoption (:func:`verdict`).
"""

from __future__ import annotations

import itertools

import numpy as np
from place_folds_grid import diff_of, links_of, right_in_map
from place_stress import LEAVE, Hold, leaving_figures

from topo_nav.mapping.sequence import SequenceConfig, localise_differences

STANDOUTS = (0.0, 0.5, 1.0, 1.5)  # z of the held node's difference in its frame's row
NEARS = (0.25, 0.5, 1.0, 1.5, 2.0)  # slack, in the row's sd, to the best node near it
#: The shipped hold (``SequenceConfig``'s ``hold_standout``, ``hold_near``), the one
#: :func:`choose` picked on the choosing part (``bench_place_folds.py`` writes its grid).
CANDIDATE = Hold(standout=SequenceConfig().hold_standout, near=SequenceConfig().hold_near)


def negatives_held(d, parts: list[slice], sc: SequenceConfig, hold: Hold | None) -> np.ndarray:
    """On each part of ``parts`` a map of its first half's summer views, its first half's
    winter views as positives and its second half's as real negatives, each a run:
    ``(negatives in the map, negatives, right answers in the map, right answers, wrong
    answers in the map)`` summed over the parts (``hold`` None: ``sc``'s own in-map flags)."""
    out = np.zeros(5, dtype=int)
    for s in parts:
        mid = (s.start + s.stop) // 2
        m, links = slice(s.start, mid), links_of(d, slice(s.start, mid))
        kept = []
        for q in (m, slice(mid, s.stop)):
            diff = diff_of(d, q, m)
            ans = localise_differences(diff, sc, links)
            kept.append((ans, ans.in_map if hold is None else hold.in_map(ans, diff, sc)))
        (pos, pos_in), (_, neg_in) = kept
        right = np.abs(pos.node - np.arange(mid - s.start)) <= 1
        out += [neg_in.sum(), neg_in.size, np.sum(pos_in & right), right.sum(),
                np.sum(pos_in & ~right)]  # fmt: skip
    return out


def figures(d, sc: SequenceConfig, hold: Hold | None, parts, report: bool) -> dict:
    """What the rule is judged on, over the choosing (or the ``report``) part: right and
    in the map per fold, the negatives (:func:`negatives_held` over the folds and the
    whole part) and the runs that leave the map (frames until refused, wrong answers in
    the map, per fold)."""
    choose, whole_c, folds_r, whole_r = parts
    folds, whole = (folds_r, whole_r) if report else (choose, whole_c)
    span = slice(len(choose), None) if report else slice(0, len(choose))
    leaving = leaving_figures(d, sc, hold, parts, diff_of, links_of)
    return {
        "right": right_in_map(d, whole, folds, sc, hold),
        "negatives": negatives_held(d, [*folds, whole], sc, hold),
        **{kind: leaving[kind][:, span] for kind in LEAVE},
    }


def admissible(f: dict, base: dict) -> bool:
    """The choice's conditions: no real negative in the map, no wrong answer in the map
    past the end, and no more wrong ones in the splices than ``base`` (no hold)."""
    return (
        f["negatives"][0] == 0
        and f["past the end"][1].sum() == 0
        and f["spliced in"][1].sum() <= base["spliced in"][1].sum()
    )


def choose(d, sc: SequenceConfig, parts) -> tuple[list, dict, Hold]:
    """The grid on the choosing part: ``(rows, figures without a hold, chosen)``, each row
    ``(hold, figures, admissible)``; the chosen hold has the most right answers in the
    map (mean over the choosing folds) among the admissible, ties to the stricter."""
    base = figures(d, sc, None, parts, report=False)
    rows = []
    for standout, near in itertools.product(STANDOUTS, NEARS):
        hold = Hold(standout=standout, near=near)
        f = figures(d, sc, hold, parts, report=False)
        rows.append((hold, f, admissible(f, base)))
    ok = [r for r in rows if r[2]]
    best = max(ok, key=lambda r: (np.mean(r[1]["right"]), r[0].standout, -r[0].near))
    return rows, base, best[0]


def cells(f: dict) -> str:
    """A table row's figures."""
    neg, n, right, r, wrong = f["negatives"]
    leave = [f"{f[k][0].max()} / {f[k][1].sum()} ({', '.join(map(str, f[k][1]))})" for k in LEAVE]
    return (
        ", ".join(f"{v:.1%}" for v in f["right"])
        + f" (mean **{np.mean(f['right']):.1%}**) | {neg} of {n} | {right / max(r, 1):.1%}, "
        f"{wrong} wrong | " + " | ".join(leave)
    )


HEADER = (
    "| in-map rule | right and in the map, per fold | real negatives in the map | right "
    "answers in the map (negatives' maps), wrong in the map | past the end: frames until "
    "refused / wrong in the map | spliced in: frames until refused / wrong in the map |"
)


def verdict(base: dict, cand: dict, whole: tuple[float, float]) -> tuple[bool, str]:
    """Whether the report part meets the pre-set adoption conditions: right and in the map
    rises on the report folds and on the whole half in one run (``whole``: without the
    hold, with it), no real negative is accepted and the splices are no worse; and a
    sentence saying so (the lead adopted the hold as the default whatever it says:
    :func:`section` states that apart)."""
    tests = {
        "right and in the map rises on the report folds": np.mean(cand["right"])
        > np.mean(base["right"]),
        "no real negative in the map": cand["negatives"][0] == 0,
        "splices no worse than without the hold": cand["spliced in"][1].sum()
        <= base["spliced in"][1].sum(),
        "the whole half in one run rises": whole[1] > whole[0],
    }
    failed = [k for k, v in tests.items() if not v]
    text = "met" if not failed else "not met (" + "; ".join(failed) + ")"
    return not failed, text


def adoption(base: dict, cand: dict, whole: tuple[float, float], met: bool) -> str:
    """The sentence on the adoption: by the conditions, or by the lead's decision with
    what it costs in the report part's splices."""
    if met:
        return "Adopted as the default."
    more = int(cand["spliced in"][1].sum() - base["spliced in"][1].sum())
    return (
        "Adopted as the default nonetheless, by the lead's decision, and said so: "
        f"{more:+d} spliced frame(s) in the map on the report part "
        f"({cand['spliced in'][1].sum()} against {base['spliced in'][1].sum()}) against "
        f"{100 * (whole[1] - whole[0]):+.1f} points of right answers in the map on the whole "
        "half."
    )


def section(d, sc: SequenceConfig, parts, every: slice, what: str) -> tuple[list[str], Hold]:
    """The BENCHMARKS.md subsection (the grid on the choosing part, then the report
    part), and the hold chosen; ``d`` is the shipped descriptor (``what`` names it) and
    ``sc`` the filter without a hold of its own (``place_folds_grid.UNHELD``)."""
    if sc.hold_standout is not None:
        raise ValueError("the grid's base filter must have no hold (hold_standout None)")
    rows, unheld, chosen = choose(d, sc, parts)
    dash = "|---" * 6 + "|"
    lines = [
        "",
        "### The in-map hold backed by each frame, shipped (`tools/place_hold.py`)",
        "",
        "A locked run stays in the map below `min_score` only while the current frame "
        "itself backs the held node (`mapping.hold.frame_backing`, on the difference "
        "matrix the filter scores): the node's difference stands out of the frame's row "
        "by `standout` standard deviations, no node within `exclude` (10) of it matches "
        "the frame better by more than `near` of them (a belief lagging behind the run "
        "is not backed), and it is not the route's last node (a run just past the end "
        "still looks like it); the lock is `mapping.hold.held`'s, with no score floor. "
        "Chosen on the choosing part alone: the most right answers in the map on the "
        "choosing folds with no real negative in the map (each choosing fold and the "
        "whole part: a map of its first half, its second half's winter views, one run), "
        "no wrong answer in the map past the end and no more in the splices than "
        "without the hold; ties to the stricter. Figures on the choosing part; splices and "
        "past the end as in the table above. An in-map rule moves no answer, so the "
        "recovery, weather and course checks above (top-1) are the shipped row's. "
        f"Descriptor: {what}.",
        "",
        HEADER,
        dash,
        f"| no hold (`min_score` {sc.min_score:g} alone) | {cells(unheld)} |",
    ]
    for hold, f, ok in rows:
        mark = " (**chosen**)" if hold == chosen else "" if ok else " (not admissible)"
        lines.append(f"| standout {hold.standout:g}, near {hold.near:g}{mark} | {cells(f)} |")
    base = figures(d, sc, None, parts, report=True)
    cand = figures(d, sc, chosen, parts, report=True)
    whole = (right_in_map(d, every, [every], sc)[0], right_in_map(d, every, [every], sc, chosen)[0])
    met, text = verdict(base, cand, whole)
    same = "is the one chosen here." if chosen == CANDIDATE else f"is not ({chosen.label()})."
    lines += [
        "",
        f"On the report part (folds 5-7, their negatives and their runs that leave the map; "
        f"the whole half in one run, the CLI's count: no hold {whole[0]:.1%}, the "
        f"hold {whole[1]:.1%}):",
        "",
        HEADER,
        dash,
        f"| no hold | {cells(base)} |",
        f"| {chosen.label()} | {cells(cand)} |",
        "",
        f"The pre-set adoption conditions (on the report part: right and in the map rises, "
        f"no real negative in the map, splices no worse than without the hold; the whole "
        f"half rises) are {text}. {adoption(base, cand, whole, met)} The shipped hold "
        f"(`SequenceConfig.hold_standout` {CANDIDATE.standout:g}, `hold_near` "
        f"{CANDIDATE.near:g}) {same}",
    ]
    return lines, chosen
