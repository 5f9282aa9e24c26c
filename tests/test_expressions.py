"""Expressions of t: exact derivatives, and rejection of anything outside the whitelist."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import quadsim.world.expressions as expressions
from quadsim.errors import ExpressionError
from quadsim.world.expressions import CheckBudget, parse_expression

T = np.linspace(0.1, 3.0, 57)

CASES = [
    ("cos(t)", lambda t: (np.cos(t), -np.sin(t), -np.cos(t))),
    ("t + 2", lambda t: (t + 2, np.ones_like(t), np.zeros_like(t))),
    ("pi/3", lambda t: (np.full_like(t, np.pi / 3), 0 * t, 0 * t)),
    ("-8 - 2.4*sin(pi*t/4)", lambda t: (-8 - 2.4 * np.sin(np.pi * t / 4), -2.4 * np.pi / 4 * np.cos(np.pi * t / 4),
                                        2.4 * (np.pi / 4) ** 2 * np.sin(np.pi * t / 4))),
    ("t**3 - 2*t", lambda t: (t**3 - 2 * t, 3 * t**2 - 2, 6 * t)),
    ("exp(-t)*sin(2*t)", lambda t: (np.exp(-t) * np.sin(2 * t),
                                    np.exp(-t) * (2 * np.cos(2 * t) - np.sin(2 * t)),
                                    np.exp(-t) * (-3 * np.sin(2 * t) - 4 * np.cos(2 * t)))),
    ("1/(1 + t**2)", lambda t: (1 / (1 + t**2), -2 * t / (1 + t**2) ** 2, (6 * t**2 - 2) / (1 + t**2) ** 3)),
    ("sqrt(t)", lambda t: (np.sqrt(t), 0.5 / np.sqrt(t), -0.25 * t**-1.5)),
]  # fmt: skip


@pytest.mark.parametrize(("text", "exact"), CASES)
def test_jets_match_closed_forms(text, exact):
    values = parse_expression(text).evaluate(T)
    for got, want in zip(values, exact(T)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("text", [
    "atan2(sin(t), cos(t) + 2)", "tanh(t - 1)", "log(1 + t)", "cosh(t)/sinh(t + 1)", "hypot(t, 1)", "2**t",
    "t**t", "asin(t/4)", "acos(t/4)", "atan(t)", "tan(t/3)", "pow(t, 2.5)", "max(t, 1)*min(t, 2)",
])  # fmt: skip
def test_jets_match_finite_differences(text):
    expr = parse_expression(text)
    h = 1e-5
    f, df, ddf = expr.evaluate(T)
    fp, fm = expr.value(T + h), expr.value(T - h)
    smooth = np.abs(T - 1) > 2 * h  # skip the kinks of min/max
    smooth &= np.abs(T - 2) > 2 * h
    np.testing.assert_allclose(df[smooth], ((fp - fm) / (2 * h))[smooth], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ddf[smooth], ((fp - 2 * f + fm) / h**2)[smooth], rtol=1e-3, atol=1e-3)


def test_constants_are_folded():
    assert parse_expression("2*pi/4").constant == pytest.approx(np.pi / 2)
    assert parse_expression(3).constant == 3.0
    assert parse_expression("t").constant is None


@pytest.mark.parametrize(("text", "why"), [
    ("__import__('os').system('true')", "only the allowed functions may be called"),
    ("__import__('os')", "'__import__' is not allowed"),
    ("().__class__", "Attribute is not allowed"),
    ("t.real", "Attribute is not allowed"),
    ("[1, 2][0]", "not allowed"),
    ("lambda: 1", "Lambda is not allowed"),
    ("[x for x in (1,)]", "not allowed"),
    ("'abc'", "only numbers"),
    ("x + 1", "unknown name 'x'"),
    ("open('f')", "function 'open' is not allowed"),
    ("sin(t, 2)", "takes 1 argument"),
    ("sin(x=t)", "keyword"),
    ("9**9**9", "overflows"),
    ("10**400", "overflows"),
    ("1e999", "not finite"),
    ("t**1000", "exponent 1000 is too large"),
    ("log(-1)", "undefined"),
    ("1/0", "undefined"),
    ("t +", "not a valid expression"),
    ("(" * 300 + "t" + ")" * 300, "at most 500"),
    ("+".join(["t"] * 240), "too large|too deeply"),
    ("sin(" * 40 + "t" + ")" * 40, "too deeply"),
    ("True", "only numbers"),
    ("t if t else 1", "IfExp is not allowed"),
    ("t < 1", "Compare is not allowed"),
])  # fmt: skip
def test_rejections(text, why):
    with pytest.raises(ExpressionError, match=why):
        parse_expression(text)


def test_non_finite_values_are_reported_with_the_time():
    expr = parse_expression("log(t - 1)")
    with pytest.raises(ExpressionError, match=r"not finite at t = 0\.1"):
        expr.evaluate(T)


# --------------------------------------------------------------------------------------
# The finiteness check of long grids: interval bounds, then points where they cannot prove it


_LEAVES = st.sampled_from(["t", "t", "(t - 1.5)", "(t - 0.7005)", "2", "0.5", "pi", "-3"])
_UNARY = ["sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log", "log10", "sqrt", "abs",
          "sign", "floor", "ceil"]  # fmt: skip


def _combine(children):
    unary = st.builds(lambda f, a: f"{f}({a})", st.sampled_from(_UNARY), children)
    binary = st.builds(lambda a, op, b: f"({a} {op} {b})", children, st.sampled_from(["+", "-", "*", "/", "%"]),
                       children)  # fmt: skip
    power = st.builds(lambda a, c: f"{a}**{c}", children, st.sampled_from(["2", "3", "0.5", "-1", "-2", "1.5"]))
    calls = st.builds(lambda f, a, b: f"{f}({a}, {b})", st.sampled_from(["atan2", "min", "max", "hypot", "pow"]),
                      children, children)  # fmt: skip
    scaled = st.builds(lambda k, a: f"{k}*{a}", st.sampled_from(["3", "20", "0.1", "700"]), children)
    return unary | binary | power | calls | scaled


EXPRESSIONS = st.recursive(_LEAVES, _combine, max_leaves=6)


def _brute_force(expr, first, stop, step):
    """The first time (and order) where the jet is not finite, evaluating every point; None if none."""
    _, bad = expr._jet(np.arange(first, stop) * step)
    return bad


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=EXPRESSIONS, stop=st.sampled_from([3000, 20_000]), step=st.sampled_from([1e-3, 3.7e-4]))
def test_interval_check_agrees_with_every_point(text, stop, step):
    """Whatever the intervals prove finite is finite at every grid point; what they find is the first bad point."""
    try:
        expr = parse_expression(text)
    except ExpressionError:
        return  # a constant part that is undefined: refused at parse time, as it should be
    truth = _brute_force(expr, 0, stop, step)
    saved = expressions.DIRECT_WORK
    expressions.DIRECT_WORK = 0  # the interval path even on this short grid
    try:
        expr.check_finite(0, stop, step, CheckBudget(10**12))
        found = None
    except ExpressionError as exc:
        found = exc.message
    finally:
        expressions.DIRECT_WORK = saved
    if truth is None:
        assert found is None, f"{text}: reported {found}, but every point is finite"
    else:
        assert found is not None, f"{text}: proven finite, but not finite at t = {truth[0]}"
        what = ("value", "first derivative", "second derivative")[truth[1]]
        assert f"{what} is not finite at t = {truth[0]:.6g} s" in found, (text, truth, found)


@pytest.mark.parametrize(("text", "bad_at"), [
    ("sin(0.3*t)*cos(0.11*t) + tanh(sin(0.05*t))", None),
    ("0.001*tan(t)", None),  # poles between the grid points: large, but finite at each
    ("log(3500.5 - t)", 3500.5),
    ("cosh(t)", 710.476),  # overflows
    ("sqrt(t - 3000)", 0.0),
    ("1/(t - 1000.00005)", None),  # the pole falls between two grid points
    ("1/(t - 1000)", 1000.0),
])  # fmt: skip
def test_a_3600_s_grid_at_1e4_s_is_checked_in_well_under_a_second(text, bad_at):
    import time

    expr = parse_expression(text)
    start = time.perf_counter()
    if bad_at is None:
        expr.check_finite(0, 36_000_000, 1e-4)
    else:
        with pytest.raises(ExpressionError, match=f"not finite at t = {bad_at:.6g} s"):
            expr.check_finite(0, 36_000_000, 1e-4)
    assert time.perf_counter() - start < 1.5, "36 M points are not evaluated one by one"


def test_an_expression_too_costly_to_prove_is_refused_with_what_to_change():
    expr = parse_expression("1/sin(1000*t + 0.5)")  # a pole every 3 ms: only points can rule them out
    with pytest.raises(ExpressionError, match=r"too costly to check.*shorten the run"):
        expr.check_finite(0, 36_000_000, 1e-4, CheckBudget(5_000_000))
