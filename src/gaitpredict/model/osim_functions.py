"""OpenSim's ``Function`` types of a joint's transform, evaluated as OpenSim evaluates them.

``parse_function`` returns (kind, f, slope): kind ``constant``, ``linear`` (``a * q``, slope a) or
``spline`` (any other function of the coordinate); ``f`` maps a coordinate value (rad or m) to
the axis's angle (rad) or translation (m). Supported: Constant, LinearFunction (no offset),
MultiplierFunction (a scale times another function), SimmSpline (Forsythe-Malcolm-Moler cubic),
NaturalCubicSpline (natural cubic), GCVSpline (read as a SimmSpline through its knots),
PiecewiseLinearFunction and PolynomialFunction (coefficients from the highest power); anything
else is a one-line error naming the function type. Splines and piecewise-linear functions
continue beyond their end knots along their end slopes, as OpenSim's do.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
from scipy.interpolate import CubicSpline

SPLINES = ("SimmSpline", "NaturalCubicSpline", "GCVSpline", "PiecewiseLinearFunction")
SUPPORTED = ("Constant", "LinearFunction", "MultiplierFunction", "PolynomialFunction") + SPLINES


def parse_function(rd, fun: ET.Element, what: str):
    """(kind, f, slope) of an OpenSim function element (module docstring); ``rd``: an ``osim_xml.Reader``."""
    tag = fun.tag
    if tag == "Constant":
        v = rd.numbers(fun, "value", what, 1)[0]
        return "constant", (lambda q, v=v: v), 0.0
    if tag == "LinearFunction":
        a, b = rd.numbers(fun, "coefficients", what, 2)
        if b != 0.0:
            rd.fail(f"{what}: LinearFunction with an offset ({b:g}) is not supported; expected coefficients 'a 0'")
        return "linear", (lambda q, a=a: a * q), a
    if tag == "MultiplierFunction":
        scale = rd.numbers(fun, "scale", what, 1)[0]
        inner = fun.find("function")
        inner = list(inner)[0] if inner is not None and len(inner) else None
        if inner is None:
            rd.fail(f"{what}: MultiplierFunction without a function")
        kind, f, slope = parse_function(rd, inner, what)
        return kind, (lambda q, f=f, s=scale: s * f(q)), slope * scale
    if tag == "PolynomialFunction":
        c = np.array(rd.numbers(fun, "coefficients", what))
        if c.size == 0:
            rd.fail(f"{what}: PolynomialFunction without coefficients")
        return "spline", (lambda q, c=c: float(np.polyval(c, q))), float("nan")
    if tag in SPLINES:
        x = np.array(rd.numbers(fun, "x", what))
        y = np.array(rd.numbers(fun, "y", what))
        if x.size != y.size or x.size < 2 or np.any(np.diff(x) <= 0):
            rd.fail(f"{what}: {tag} expected increasing x and as many y values")
        if tag == "PiecewiseLinearFunction":
            f = piecewise_linear(x, y)
        elif tag == "NaturalCubicSpline":
            f = natural_spline(x, y)
        else:
            f = fmm_spline(x, y)
        return "spline", f, float("nan")
    rd.fail(f"{what}: transform function {tag} is not supported; expected one of {', '.join(SUPPORTED)}")


def _extrapolated(x: np.ndarray, y: np.ndarray, inside, slope0: float, slope1: float):
    """``inside`` on [x0, xn], straight lines along the end slopes beyond."""

    def f(q: float) -> float:
        if q < x[0]:
            return float(y[0] + (q - x[0]) * slope0)
        if q > x[-1]:
            return float(y[-1] + (q - x[-1]) * slope1)
        return float(inside(q))

    return f


def piecewise_linear(x: np.ndarray, y: np.ndarray):
    """OpenSim's PiecewiseLinearFunction: straight lines between the knots."""
    s = np.diff(y) / np.diff(x)
    return _extrapolated(x, y, lambda q: np.interp(q, x, y), s[0], s[-1])


def natural_spline(x: np.ndarray, y: np.ndarray):
    """The natural cubic spline through the knots (zero second derivative at both ends)."""
    if x.size < 3:
        return piecewise_linear(x, y)
    cs = CubicSpline(x, y, bc_type="natural")
    d = cs.derivative()
    return _extrapolated(x, y, cs, float(d(x[0])), float(d(x[-1])))


def fmm_spline(x: np.ndarray, y: np.ndarray):
    """The cubic spline of SIMM and OpenSim's SimmSpline (Forsythe, Malcolm and Moler 1977: end
    third derivatives from the cubics through the first and last four points)."""
    n = x.size
    if n < 3:
        return piecewise_linear(x, y)
    d = np.diff(x)
    b = np.empty(n)
    c = np.zeros(n)
    b[0], b[-1] = -d[0], -d[-1]
    slopes = np.diff(y) / d
    b[1:-1] = 2 * (d[:-1] + d[1:])
    c[1:-1] = slopes[1:] - slopes[:-1]
    if n > 3:
        c0 = c[2] / (x[3] - x[1]) - c[1] / (x[2] - x[0])
        cn = c[-2] / (x[-1] - x[-3]) - c[-3] / (x[-2] - x[-4])
        c[0] = c0 * d[0] ** 2 / (x[3] - x[0])
        c[-1] = -cn * d[-1] ** 2 / (x[-1] - x[-4])
    dd = np.append(d, d[-1])
    for i in range(1, n):
        t = dd[i - 1] / b[i - 1]
        b[i] -= t * dd[i - 1]
        c[i] -= t * c[i - 1]
    sigma = np.empty(n)
    sigma[-1] = c[-1] / b[-1]
    for i in range(n - 2, -1, -1):
        sigma[i] = (c[i] - dd[i] * sigma[i + 1]) / b[i]
    bb = np.empty(n)
    bb[:-1] = slopes - d * (sigma[1:] + 2 * sigma[:-1])
    bb[-1] = slopes[-1] + d[-1] * (sigma[-2] + 2 * sigma[-1])
    cc = 3 * sigma
    ddd = np.append((sigma[1:] - sigma[:-1]) / d, (sigma[-1] - sigma[-2]) / d[-1])

    def inside(q: float) -> float:
        i = int(np.clip(np.searchsorted(x, q, side="right") - 1, 0, n - 1))
        h = q - x[i]
        return y[i] + h * (bb[i] + h * (cc[i] + h * ddd[i]))

    return _extrapolated(x, y, inside, bb[0], bb[-1])
