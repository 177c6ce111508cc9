"""Language instructions that state the commanded number of cycles, in words or digits."""

from __future__ import annotations

import numpy as np

NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten",
                "eleven", "twelve")


def count_phrase(n: int, use_words: bool) -> str:
    """'three times' / '3 times' / 'once' / 'twice'."""
    if use_words and n == 1:
        return "once"
    if use_words and n == 2:
        return "twice"
    number = NUMBER_WORDS[n] if use_words and n < len(NUMBER_WORDS) else str(n)
    return f"{number} time" if n == 1 else f"{number} times"


def make_instruction(templates: tuple[str, ...], n: int, rng: np.random.Generator, arm: str) -> str:
    """Pick a template and fill `{count}` (e.g. 'three times') and `{arm}` ('left'/'right')."""
    template = templates[int(rng.integers(len(templates)))]
    return template.format(count=count_phrase(n, use_words=bool(rng.integers(2))), arm=arm)
