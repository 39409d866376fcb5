"""A command line's selections of a sweep or study, parsed: lists, seeds and their ranges, budgets, and a
method label split into its agent and ablation. Each names its field when it refuses a value."""

from __future__ import annotations

import re


def parse_list(text: str | None, field: str) -> list[str] | None:
    """'a,b, c' -> ['a', 'b', 'c']; None or '' -> None."""
    if text is None or not str(text).strip():
        return None
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ValueError(f"{field}: empty list {text!r}")
    return items


def parse_seeds(text: str | None, field: str = "seeds") -> list[int] | None:
    """'1,2,3' or '1-5' or '1-3,7' -> sorted unique ints."""
    items = parse_list(text, field)
    if items is None:
        return None
    seeds: list[int] = []
    for item in items:
        m = re.fullmatch(r"(\d+)-(\d+)", item)
        try:
            if m:
                lo, hi = int(m.group(1)), int(m.group(2))
                if lo > hi:
                    raise ValueError
                seeds += range(lo, hi + 1)
            else:
                seeds.append(int(item))
        except ValueError:
            raise ValueError(f"{field}: {item!r} is not a seed (non-negative integer) or a range a-b") from None
    if any(s < 0 for s in seeds):
        raise ValueError(f"{field}: seeds must be >= 0, got {text!r}")
    return sorted(set(seeds))


def parse_budget(text, field: str = "budget") -> int:
    """'500000', '500k', '1m' -> env steps."""
    s = str(text).strip().lower().replace("_", "")
    mult = 1
    if s.endswith("k"):
        s, mult = s[:-1], 1000
    elif s.endswith("m"):
        s, mult = s[:-1], 1_000_000
    try:
        value = int(float(s) * mult)
    except ValueError:
        raise ValueError(f"{field}: {text!r} is not a number of env steps (e.g. 500000 or 500k)") from None
    if value <= 0 or value != float(s) * mult:
        raise ValueError(f"{field}: must be a positive whole number of env steps, got {text!r}")
    return value


def split_method(method: str) -> tuple[str, str | None]:
    """'ccfdm+no_curiosity' -> ('ccfdm', 'no_curiosity'); 'rad' -> ('rad', None)."""
    agent, _, ablation = method.partition("+")
    return agent, (ablation or None)
