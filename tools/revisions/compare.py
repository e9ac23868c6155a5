#!/usr/bin/env python
"""Compare two fingerprints written by fingerprint.py.

    python compare.py before.json after.json [--rtol 1e-12] [--atol-factor 1e-14] [--all]
        [--common] [--ignore REGEX ...]

Per case and quantity: the before and after values, the relative difference
|a - b| / max(|a|, |b|) (per element for lists: the worst element). An element passes when
its relative difference is <= rtol, or when |a - b| <= atol_factor * scale, where scale is
  - for a list: the largest |x| of the list (before and after): this is what lets an entry
    that is zero (or near zero) next to large ones pass on round-off; for a reaction, the
    largest |x| of all the reactions of that step (the lateral reactions of a column are
    round-off next to the vertical one);
  - for ".sum" of a point array: its ".sumabs" (the sum of |x|);
  - for other scalars: |value| itself, i.e. a zero scalar must stay zero (for a scalar that
    is 0 before, the scale is the largest |x| of its sibling scalars, same key prefix).
Strings (statuses, failure messages) must be equal; a case or quantity present on one side
only fails. Reactions whose names differ between the files (renamed effects, e.g.
"dirichlet_3" -> "roller_y=0") are paired by value within each step when their number is
the same (listed at the end; --strict-names turns this off).

The table lists the entries that are not identical (all entries with --all). The final
line: max relative difference and PASS when every entry passes, else FAIL and the worst
entries. A second verdict excludes the round-off-sensitive entries: Newton residual
elements below 1e-10 (the round-off floor of the iteration, not a result) and the observed
convergence orders computed from them (keys named rate/rates/newton_rates/min_newton_rate/
newton_order); those are listed separately.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys

NOISE_KEY = re.compile(r"(^|\.)(rate|rates|newton_rates|min_newton_rate|newton_order)(\.|\[|$)")
RESIDUAL_FLOOR = 1e-10


def rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    if a is None or b is None or math.isnan(a) or math.isnan(b):
        return math.inf
    m = max(abs(a), abs(b))
    return abs(a - b) / m if m > 0 else 0.0


def same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float)
                      and math.isnan(a) and math.isnan(b))


def check(a, b, scale, rtol, atol):
    """(passes, relative difference) of one element."""
    if same(a, b):
        return True, 0.0
    if a is None or b is None:
        return False, math.inf
    r = rel(a, b)
    if math.isinf(r) or math.isnan(r):
        return False, math.inf
    return (r <= rtol or abs(a - b) <= atol * scale), r


def sibling_scale(values: dict, key: str) -> float:
    prefix = key.rsplit(".", 1)[0] if "." in key else ""
    s = 0.0
    for k, v in values.items():
        if k != key and (k.rsplit(".", 1)[0] if "." in k else "") == prefix and \
                isinstance(v, float) and math.isfinite(v):
            s = max(s, abs(v))
    return s


def compare_values(key, a, b, values_a, rtol, atol):
    """Returns (passes, worst relative difference, noise flag, note)."""
    noise = bool(NOISE_KEY.search(key))
    if isinstance(a, list) or isinstance(b, list):
        if not (isinstance(a, list) and isinstance(b, list)):
            return False, math.inf, noise, "list vs scalar"
        if len(a) != len(b):
            return False, math.inf, noise, f"length {len(a)} vs {len(b)}"
        pool = a + b
        if ".reactions." in key:  # all the reactions of the step: the force scale
            head = key.split(".reactions.")[0] + ".reactions."
            pool = [x for k, v in values_a.items() if k.startswith(head) for x in v] + b
        finite = [abs(x) for x in pool if x is not None and math.isfinite(x)]
        scale = max(finite) if finite else 0.0
        ok, worst, worst_noise_free, ok_noise_free = True, 0.0, 0.0, True
        is_res = key.endswith(".residuals")
        where = None
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            p, r = check(x, y, scale, rtol, atol)
            ok &= p
            if r > worst or where is None and r > 0:
                where = f"element {i}: {fmt(x)} -> {fmt(y)}"
            worst = max(worst, r)
            floor = is_res and x is not None and y is not None and \
                max(abs(x), abs(y)) < RESIDUAL_FLOOR
            if not floor:
                ok_noise_free &= p
                worst_noise_free = max(worst_noise_free, r)
        note = "" if where is None else f"worst {where}"
        if is_res and not ok and ok_noise_free:
            return ok, worst, True, "only residuals below the round-off floor differ; " + note
        return ok, worst, noise, note
    if key.endswith(".sum") and key[:-4] + ".sumabs" in values_a:
        scale = values_a[key[:-4] + ".sumabs"] or 0.0
    elif a == 0.0:
        scale = sibling_scale(values_a, key)
    else:
        scale = abs(a) if a is not None and math.isfinite(a) else 0.0
    ok, r = check(a, b, scale, rtol, atol)
    return ok, r, noise, ""


def pair_reactions(va: dict, vb: dict) -> tuple[dict, set]:
    """Where the reaction names of a step differ between the files (the effects renamed) but
    their number is the same, pair them by value: each before reaction (in name order) takes
    the unused after reaction with the smallest worst relative difference. Returns vb with
    the after keys renamed to the before names, and the set of (before, after) name pairs."""
    def groups(values):
        out: dict = {}
        for k in values:
            if ".reactions." in k:
                head, name = k.split(".reactions.", 1)
                out.setdefault(head, []).append(name)
        return out

    ga, gb = groups(va), groups(vb)
    renamed = dict(vb)
    pairs = set()
    for head, names_a in ga.items():
        names_b = gb.get(head, [])
        if set(names_a) == set(names_b) or len(names_a) != len(names_b):
            continue
        free = sorted(names_b)
        for na in sorted(names_a):
            a = va[f"{head}.reactions.{na}"]

            def distance(nb, a=a, head=head):
                b = vb[f"{head}.reactions.{nb}"]
                if len(b) != len(a):
                    return math.inf
                return max([rel(x, y) for x, y in zip(a, b, strict=True)] + [0.0])

            nb = min(free, key=distance)
            free.remove(nb)
            del renamed[f"{head}.reactions.{nb}"]
            renamed[f"{head}.reactions.{na}"] = vb[f"{head}.reactions.{nb}"]
            if na != nb:
                pairs.add((na, nb))
    return renamed, pairs


def fmt(v) -> str:
    if isinstance(v, list):
        if len(v) <= 3:
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return f"[{fmt(v[0])}, ... ({len(v)})]"
    if isinstance(v, float):
        return f"{v:.16g}"
    return str(v)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--rtol", type=float, default=1e-12)
    parser.add_argument("--atol-factor", type=float, default=1e-14)
    parser.add_argument("--all", action="store_true", help="list identical entries too")
    parser.add_argument("--worst", type=int, default=15, help="worst entries to list")
    parser.add_argument("--ignore", action="append", default=[], metavar="REGEX",
                        help="skip the quantities whose key matches (repeatable)")
    parser.add_argument("--strict-names", action="store_true",
                        help="do not pair renamed reactions by value")
    parser.add_argument("--common", action="store_true",
                        help="compare only the cases present in both files")
    args = parser.parse_args()
    fa, fb = json.load(open(args.before)), json.load(open(args.after))
    A, B = fa["cases"], fb["cases"]
    sa = fa.get("meta", {}).get("settings", {})
    sb = fb.get("meta", {}).get("settings", {})
    def effective(settings: dict) -> dict:  # what the runs used (not the "why" texts)
        return {name: {k: v for k, v in d.items() if k != "why"}
                for name, d in settings.get("demos", {}).items()}

    if effective(sa) != effective(sb) or sa.get("runs") != sb.get("runs"):
        print("WARNING: the two fingerprints were made with different demo settings or runs:\n"
              f"  before: {sa}\n  after:  {sb}\n")
    print(f"before: {fa.get('meta', {}).get('tree')} {fa.get('meta', {}).get('revision')}")
    print(f"after:  {fb.get('meta', {}).get('tree')} {fb.get('meta', {}).get('revision')}\n")
    ignore = [re.compile(r) for r in args.ignore]

    def skip(key: str) -> bool:
        return any(r.search(key) for r in ignore)

    rows = []  # (case, key, before, after, rel, ok, noise, note)
    renames = []
    for case in sorted(set(A) & set(B) if args.common else set(A) | set(B)):
        if case not in A or case not in B:
            rows.append((case, "<case>", "present" if case in A else "missing",
                         "present" if case in B else "missing", math.inf, False, False, ""))
            continue
        a, b = A[case], B[case]
        if a.get("status") != b.get("status"):
            rows.append((case, "<status>", a.get("status"), b.get("status"), math.inf, False,
                         False, ""))
        for key in sorted(k for k in set(a["strings"]) | set(b["strings"]) if not skip(k)):
            x, y = a["strings"].get(key, "<missing>"), b["strings"].get(key, "<missing>")
            rows.append((case, key, x, y, 0.0 if x == y else math.inf, x == y, False, "string"))
        va, vb = a["values"], b["values"]
        if not args.strict_names:
            vb, pairs = pair_reactions(va, vb)
            if pairs:
                renames.append((case, sorted(pairs)))
        for key in sorted(k for k in set(va) | set(vb) if not skip(k)):
            if key not in va or key not in vb:
                rows.append((case, key, fmt(va.get(key, "<missing>")),
                             fmt(vb.get(key, "<missing>")), math.inf, False, False, "missing"))
                continue
            ok, r, noise, note = compare_values(key, va[key], vb[key], va, args.rtol,
                                                args.atol_factor)
            rows.append((case, key, fmt(va[key]), fmt(vb[key]), r, ok, noise, note))
    shown = rows if args.all else [r for r in rows if r[4] != 0.0 or not r[5]]
    w_case = max([len(r[0]) for r in shown] + [4])
    w_key = min(max([len(r[1]) for r in shown] + [8]), 70)
    print(f"{'case':{w_case}s}  {'quantity':{w_key}s}  {'before':>24s}  {'after':>24s}  "
          f"{'rel diff':>9s}  verdict")
    for case, key, x, y, r, ok, noise, note in shown:
        verdict = "ok" if ok else ("FAIL (noise-sensitive)" if noise else "FAIL")
        if note:
            verdict += f"  [{note}]"
        print(f"{case:{w_case}s}  {key:{w_key}s}  {str(x):>24s}  {str(y):>24s}  "
              f"{r:9.2e}  {verdict}")
    if renames:
        print("\nreactions renamed between the files, paired by value (before -> after):")
        for case, pairs in renames:
            print(f"  {case}: " + ", ".join(f"{x} -> {y}" for x, y in pairs))
    n = len(rows)
    finite = [r[4] for r in rows if math.isfinite(r[4])]
    max_rel = max([r[4] for r in rows] + [0.0])
    failed = [r for r in rows if not r[5]]
    hard = [r for r in failed if not r[6]]
    print(f"\n{n} entries compared ({len(rows) - len(shown)} identical not shown), "
          f"{len(failed)} outside tolerance ({len(failed) - len(hard)} of them "
          f"round-off-sensitive); max finite rel diff "
          f"{max(finite + [0.0]):.3e}")
    if failed:
        print("worst entries:")
        for case, key, x, y, r, _ok, noise, note in sorted(failed, key=lambda t: -t[4])[
                :args.worst]:
            print(f"  {case} {key}: {x} -> {y} (rel {r:.2e}){' noise-sensitive' if noise else ''}"
                  f"{' ' + note if note else ''}")
    print(f"excluding round-off-sensitive entries: {'PASS' if not hard else 'FAIL'} "
          f"({len(hard)} failing)")
    max_failed = max([r[4] for r in failed] + [0.0])
    print(f"max relative difference {max_rel:.3e} (of the entries outside the absolute "
          f"round-off allowance: {max_failed:.3e}): {'PASS' if not failed else 'FAIL'}")
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
