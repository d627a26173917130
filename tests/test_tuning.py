"""Every constant in Tuning has a unit, a valid range and a reason, and values outside the range
are refused with an error that names the field (issue 14, item 3)."""

import inspect
import math
import re
from dataclasses import fields

import pytest

from mavfdi import tuning as tuning_mod
from mavfdi.tuning import PAPER_GAINS, RANGES, Tuning

NAMES = [f.name for f in fields(Tuning)]
#: a unit, or the word that says the value has none
UNIT = re.compile(r"(\b(s|Hz|us|N m|rad/s|1/s|steps|samples|sigmas?|fraction|dimensionless|multiple|share|times)\b"
                  r"|rad/s\^[23]|\(rad/s\)\^2|delta\^)")


def doc_comments() -> dict[str, str]:
    """The ``#:`` comment block right above each field of the dataclass, by field name."""
    lines = inspect.getsource(Tuning).splitlines()
    out, block = {}, []
    for line in lines:
        s = line.strip()
        if s.startswith("#:"):
            block.append(s[2:].strip())
            continue
        m = re.match(r"(\w+): float = ", s)
        if m:
            out[m.group(1)] = " ".join(block)
        block = [] if not s.startswith("#") else block
    return out


def test_every_field_has_a_range_and_its_default_is_inside():
    assert set(RANGES) == set(NAMES)
    t = Tuning()
    for name in NAMES:
        lo, hi = RANGES[name]
        assert lo <= getattr(t, name) <= hi, name


def test_every_field_has_a_comment_with_a_unit_and_a_reason():
    docs = doc_comments()
    assert set(docs) == set(NAMES)
    for name, text in docs.items():
        assert len(text) >= 40, f"{name}: no reason given ({text!r})"
        assert UNIT.search(text) or name.endswith(("_s", "_hz", "_us", "_rad_s", "_nm", "_per_s")), \
            f"{name}: no unit in {text!r}"


@pytest.mark.parametrize("name", NAMES)
def test_values_outside_the_range_are_refused_naming_the_field(name):
    lo, hi = RANGES[name]
    bad = [math.nan, "1"]
    bad.append(lo - max(abs(lo), 1.0))
    if math.isfinite(hi):
        bad.append(hi + max(abs(hi), 1.0))
    for v in bad:
        with pytest.raises(ValueError, match=rf"tuning {name} = .* outside its valid range"):
            Tuning().with_(**{name: v})
    # the ends of the range are valid
    Tuning().with_(**{name: lo})
    if math.isfinite(hi):
        Tuning().with_(**{name: hi})


def test_unknown_keys_are_refused():
    with pytest.raises(ValueError, match="unknown tuning key"):
        Tuning().with_(lamda=10.0)


def test_the_paper_gains_are_valid_tuning_values():
    tn = Tuning().paper_gains()
    for k, v in PAPER_GAINS.items():
        assert getattr(tn, k) == v
    assert tuning_mod.PAPER_GAINS is PAPER_GAINS
