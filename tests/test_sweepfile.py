"""Sweep files (jaxsal.sweepfile): format, grid / random configurations, errors, fuzz."""

import math
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxsal.params import TrackerParams
from jaxsal.presets import PRESETS as TRACKER_MODES
from jaxsal.sweepfile import (
    MAX_CONFIGURATIONS,
    Range,
    SweepFileError,
    SweepSpec,
    configurations,
    describe,
    load_sweep,
    parse_sweep,
    split_valid,
)

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "sweep.toml"
DEV = ("Couple", "Crossing", "Girl", "Jogging-1", "MotorRolling", "vot2015_bag")

DOC = """
[sweep]
mode = "asvm"
particles = 128
tracker_seed = 3
batch = 16
sequences = ["Girl", "Couple"]
metric = "precision_20"

[params]
lam = [10.0, 17.5, 25]
svm_weight = { min = 0.0, max = 4.0, num = 5 }
sigma_pos = 0.2
"""


# --------------------------------------------------------------------------- the example file


def test_example_file_round_trip():
    spec = load_sweep(EXAMPLE)
    assert isinstance(spec, SweepSpec)
    assert spec.path == str(EXAMPLE)
    assert spec.mode in TRACKER_MODES
    assert spec.sequences == DEV
    assert spec.metric in ("auc", "precision_20")
    assert 2 <= len(spec.swept) <= 3
    configs = configurations(spec)
    assert 1 < len(configs) <= 12
    assert len(configs) == spec.grid_size()
    valid, bad = split_valid(configs)
    assert bad == [] and [i for i, _ in valid] == list(range(len(configs)))
    assert len({describe(c) for c in configs}) == len(configs)
    # parse_sweep of the same text gives the same spec (but for the path)
    again = parse_sweep(EXAMPLE.read_text(encoding="utf-8"), str(EXAMPLE))
    assert again == spec
    # random sampling works on it too
    assert len(configurations(spec, random=5, seed=2)) == 5


def test_example_file_every_line_commented():
    for line in EXAMPLE.read_text(encoding="utf-8").splitlines():
        if line.strip():
            assert "#" in line, line


def test_example_docstring_format_parses():
    spec = parse_sweep(DOC, "sweep.toml")
    assert (spec.mode, spec.particles, spec.tracker_seed, spec.batch) == ("asvm", 128, 3, 16)
    assert spec.sequences == ("Girl", "Couple")
    assert spec.metric == "precision_20"
    assert spec.fixed == {"sigma_pos": 0.2}
    assert spec.axes == {"lam": (10.0, 17.5, 25.0)}
    assert spec.ranges == {"svm_weight": Range(0.0, 4.0, 5, False)}
    assert spec.order == ("lam", "svm_weight", "sigma_pos")
    assert all(type(v) is float for v in spec.axes["lam"])


def test_defaults():
    spec = parse_sweep("")
    assert spec == SweepSpec(path="<sweep>")
    assert (spec.mode, spec.particles, spec.tracker_seed, spec.batch, spec.sequences, spec.metric) == (
        "full", 256, 0, 64, None, "auc")
    assert configurations(spec) == [{}]
    assert configurations(spec, random=4) == [{}]
    assert describe({}) == "defaults"


# --------------------------------------------------------------------------- grid


def test_grid_order_and_size():
    spec = parse_sweep(DOC)
    configs = configurations(spec)
    assert len(configs) == 15 == spec.grid_size()
    assert configs[0] == {"lam": 10.0, "svm_weight": 0.0, "sigma_pos": 0.2}
    assert [c["svm_weight"] for c in configs[:5]] == [0.0, 1.0, 2.0, 3.0, 4.0]  # last swept field fastest
    assert [c["lam"] for c in configs[::5]] == [10.0, 17.5, 25.0]
    assert all(list(c) == ["lam", "svm_weight", "sigma_pos"] for c in configs)
    assert all(type(v) is float for c in configs for v in c.values())
    assert configurations(spec) == configs  # deterministic


def test_grid_file_order_range_first():
    spec = parse_sweep("[params]\nsvm_weight = { min = 1, max = 2, num = 2 }\nlam = [5, 6, 7]\n")
    assert [(c["svm_weight"], c["lam"]) for c in configurations(spec)] == [
        (1.0, 5.0), (1.0, 6.0), (1.0, 7.0), (2.0, 5.0), (2.0, 6.0), (2.0, 7.0)]


def test_log_grid_is_geometric_with_exact_endpoints():
    spec = parse_sweep("[params]\nsvm_C = { min = 0.01, max = 100, num = 5, log = true }\n")
    values = [c["svm_C"] for c in configurations(spec)]
    assert values[0] == 0.01 and values[-1] == 100.0
    assert values == pytest.approx([0.01, 0.1, 1.0, 10.0, 100.0])
    one = parse_sweep("[params]\nlam = { min = 3, max = 9, num = 1 }\n")
    assert configurations(one) == [{"lam": 3.0}]


def test_nothing_swept_gives_one_configuration():
    spec = parse_sweep("[params]\nlam = 3\nsvm_weight = 1.5\n")
    assert configurations(spec) == [{"lam": 3.0, "svm_weight": 1.5}]
    assert configurations(spec, random=7, seed=1) == [{"lam": 3.0, "svm_weight": 1.5}]


def test_range_without_num_needs_random():
    spec = parse_sweep("[params]\nlam = [1, 2]\nsvm_weight = { min = 0, max = 4 }\n", "s.toml")
    with pytest.raises(SweepFileError, match=r"^s\.toml: \[params\] svm_weight: needs num = N for a grid, or use --random K$"):
        configurations(spec)
    assert spec.grid_size() is None
    assert len(configurations(spec, random=3)) == 3


def test_grid_too_large_refused():
    spec = parse_sweep(f"[params]\nlam = {{ min = 0, max = 1, num = {MAX_CONFIGURATIONS + 1} }}\n", "s.toml")
    with pytest.raises(SweepFileError, match=r"s\.toml: \[params\]: the grid has"):
        configurations(spec)
    spec = parse_sweep("[params]\nlam = { min = 0, max = 1, num = 1000000000000000000000 }\n")
    with pytest.raises(SweepFileError):
        configurations(spec)


# --------------------------------------------------------------------------- random


RANDOM_DOC = """
[params]
lam = [10.0, 17.5, 25.0]
svm_weight = { min = 0.5, max = 4.0 }
svm_C = { min = 0.001, max = 1000, log = true, num = 2 }
sigma_pos = 0.2
"""


def test_random_deterministic_and_within_bounds():
    spec = parse_sweep(RANDOM_DOC)
    a = configurations(spec, random=400, seed=7)
    assert a == configurations(spec, random=400, seed=7)
    assert a != configurations(spec, random=400, seed=8)
    assert len(a) == 400
    assert all(list(c) == ["lam", "svm_weight", "svm_C", "sigma_pos"] for c in a)
    assert all(type(v) is float for c in a for v in c.values())
    assert {c["lam"] for c in a} == {10.0, 17.5, 25.0}
    assert all(c["sigma_pos"] == 0.2 for c in a)
    weights = [c["svm_weight"] for c in a]
    assert all(0.5 <= g <= 4.0 for g in weights)
    assert len(set(weights)) == 400  # continuous, not the grid
    cs = [c["svm_C"] for c in a]
    assert all(0.001 <= c <= 1000 for c in cs)
    # log-uniform: about half the draws below the geometric midpoint 1 (uniform would give ~0.1%)
    below = sum(c < 1.0 for c in cs) / len(cs)
    assert 0.38 < below < 0.62
    logs = [math.log10(c) for c in cs]
    assert min(logs) < -2.0 and max(logs) > 2.0


def test_random_bad_arguments():
    spec = parse_sweep(RANDOM_DOC)
    for bad in (0, -1, True, 2.0, MAX_CONFIGURATIONS + 1):
        with pytest.raises(ValueError, match="random"):
            configurations(spec, random=bad)
    with pytest.raises(ValueError, match="seed"):
        configurations(spec, random=2, seed=-1)


# --------------------------------------------------------------------------- bad values are configurations, not errors


def test_nan_and_out_of_range_values_parse_and_are_bad():
    spec = parse_sweep("[params]\nlam = [1.0, nan, inf]\nvelocity = [0.5, 2.0]\n")
    assert math.isnan(spec.axes["lam"][1]) and spec.axes["lam"][2] == math.inf
    configs = configurations(spec)
    assert len(configs) == 6
    valid, bad = split_valid(configs)
    assert [i for i, _ in valid] == [0]
    assert [i for i, _, _ in bad] == [1, 2, 3, 4, 5]
    reasons = {i: r for i, _, r in bad}
    assert reasons[1] == "config 1 (lam=1 velocity=2): velocity = 2 is above its maximum 1"
    assert reasons[2] == "config 2 (lam=nan velocity=0.5): lam is NaN"
    assert reasons[4] == "config 4 (lam=inf velocity=0.5): lam is inf"
    assert reasons[3] == "config 3 (lam=nan velocity=2): lam is NaN; velocity = 2 is above its maximum 1"
    assert valid[0][1] == {"lam": 1.0, "velocity": 0.5}


def test_nan_range_parses():
    spec = parse_sweep("[params]\nlam = { min = nan, max = 1, num = 2 }\nsvm_weight = { min = -inf, max = inf }\n")
    valid, bad = split_valid(configurations(spec, random=3))
    assert valid == [] and len(bad) == 3
    assert all("lam is NaN" in r for _, _, r in bad)


def test_split_valid_saliency_weights_and_defaults():
    configs = configurations(parse_sweep("[params]\nw_color = 0\nw_intensity = 0\nw_motion = [0, 0.5]\n"))
    valid, bad = split_valid(configs)
    assert [i for i, _ in valid] == [1]
    assert bad[0][2].endswith("w_color, w_intensity, w_motion are all 0")
    # the defaults fill in the rest: an empty configuration is valid
    assert split_valid([{}]) == ([(0, {})], [])
    assert TrackerParams(**{**TrackerParams()._asdict(), **valid[0][1]}).w_motion == 0.5


def test_describe():
    assert describe({"lam": 17.5, "svm_weight": 2.0}) == "lam=17.5 svm_weight=2"
    assert describe({"svm_C": 1e-5, "lam": float("-inf")}) == "svm_C=1e-05 lam=-inf"


# --------------------------------------------------------------------------- file errors


ERRORS = [
    # (document, text the message must contain)
    ("lam = [", "invalid TOML"),
    ("[sweep]\nmode = 'full'\nmode = 'color'\n", "invalid TOML"),
    ("[sweeps]\n", "sweeps: unknown top-level key (did you mean 'sweep'?)"),
    ("mode = 'full'\n", "mode: unknown top-level key (put it in [sweep])"),
    ("lam = 1\n", "lam: unknown top-level key (a TrackerParams field: put it in [params])"),
    ("sweep = 3\n", "sweep: must be a table"),
    ("params = [1]\n", "params: must be a table"),
    ("[sweep]\nmdoe = 'full'\n", "[sweep] mdoe: unknown key (did you mean 'mode'?)"),
    ("[sweep]\nlam = 1\n", "[sweep] lam: unknown key (a TrackerParams field: put it in [params])"),
    ("[sweep]\nmode = 'ful'\n", "[sweep] mode: must be one of color, saliency, fused, asvm, full, paper, got 'ful' (did you mean 'full'?)"),
    ("[sweep]\nmode = 3\n", "[sweep] mode: must be one of"),
    ("[sweep]\nparticles = 0\n", "[sweep] particles: must be an integer >= 1, got 0"),
    ("[sweep]\nparticles = 256.0\n", "[sweep] particles: must be an integer >= 1, got 256.0"),
    ("[sweep]\nparticles = true\n", "[sweep] particles: must be an integer >= 1, got a boolean"),
    ("[sweep]\nparticles = '256'\n", "[sweep] particles: must be an integer >= 1, got a string"),
    ("[sweep]\nbatch = -4\n", "[sweep] batch: must be an integer >= 1"),
    ("[sweep]\ntracker_seed = -1\n", "[sweep] tracker_seed: must be an integer in [0, 4294967295], got -1"),
    ("[sweep]\ntracker_seed = 4294967296\n", "[sweep] tracker_seed: must be an integer in [0, 4294967295]"),
    ("[sweep]\ntracker_seed = 1.5\n", "[sweep] tracker_seed: must be an integer"),
    ("[sweep]\nmetric = 'AUC'\n", "[sweep] metric: must be one of auc, precision_20, got 'AUC' (did you mean 'auc'?)"),
    ("[sweep]\nmetric = ['auc']\n", "[sweep] metric: must be one of auc, precision_20, got a list"),
    ("[sweep]\nsequences = 'Girl'\n", "[sweep] sequences: must be a list of target names, got a string"),
    ("[sweep]\nsequences = []\n", "[sweep] sequences: is an empty list"),
    ("[sweep]\nsequences = ['Girl', 3]\n", "[sweep] sequences: element 2 must be a target name, got a number"),
    ("[sweep]\nsequences = ['Girl', '']\n", "[sweep] sequences: element 2 must be a target name, got an empty string"),
    ("[sweep]\nsequences = ['Girl', 'Girl']\n", "[sweep] sequences: lists 'Girl' twice"),
    ("[params]\nlamda = 1\n", "[params] lamda: unknown parameter (did you mean 'lam'?)"),
    ("[params]\nlam_rng = 1\n", "[params] lam_rng: unknown parameter (did you mean 'lam_ring'?)"),
    ("[params]\nzzz = 1\n", "[params] zzz: unknown parameter (not a TrackerParams field)"),
    ("[params]\nparticles = 1\n", "[params] particles: unknown parameter (put it in [sweep])"),
    ('[params]\n"a b" = 1\n', "[params] 'a b': unknown parameter"),
    ("[params]\nlam = true\n", "[params] lam: must be a number, a list of numbers or a range"),
    ("[params]\nlam = '17.5'\n", "[params] lam: must be a number, a list of numbers or a range { min = A, max = B, num = N }, got a string"),
    ("[params]\nlam = 1979-05-27\n", "[params] lam: must be a number, a list of numbers or a range { min = A, max = B, num = N }, got a date/time"),
    ("[params]\nlam = []\n", "[params] lam: is an empty list"),
    ("[params]\nlam = [[1.0, 2.0]]\n", "[params] lam: element 1 is a list: nested lists are not allowed"),
    ("[params]\nlam = [1.0, true]\n", "[params] lam: element 2 must be a number, got a boolean"),
    ("[params]\nlam = [1.0, '2']\n", "[params] lam: element 2 must be a number, got a string"),
    ("[params]\nlam = [1.0, {min = 1, max = 2}]\n", "[params] lam: element 2 must be a number, got a table"),
    ("[params]\nlam = [1e10, 1000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000]\n",  # noqa: E501 - a literal that overflows float64
     "[params] lam: 1000"),
    ("[params]\nsvm_weight = { min = 0, max = 1, step = 0.1 }\n", "[params] svm_weight: unknown range key 'step'"),
    ("[params]\nsvm_weight = { min = 0, max = 1, nm = 3 }\n", "[params] svm_weight: unknown range key 'nm' (did you mean 'num'?)"),
    ("[params]\nsvm_weight = { max = 1 }\n", "[params] svm_weight: a range needs min (it has max)"),
    ("[params]\nsvm_weight = { min = 1 }\n", "[params] svm_weight: a range needs max (it has min)"),
    ("[params]\nsvm_weight = {}\n", "[params] svm_weight: a range needs min (it has no keys)"),
    ("[params.svm_weight]\nmin = 0\n", "[params] svm_weight: a range needs max"),
    ("[params]\nsvm_weight = { min = 4, max = 1 }\n", "[params] svm_weight: min (4) is above max (1)"),
    ("[params]\nsvm_weight = { min = '0', max = 1 }\n", "[params] svm_weight: min must be a number, got a string"),
    ("[params]\nsvm_weight = { min = 0, max = false }\n", "[params] svm_weight: max must be a number, got a boolean"),
    ("[params]\nsvm_weight = { min = 0, max = 1, log = true }\n", "[params] svm_weight: log = true needs min > 0, got min = 0"),
    ("[params]\nsvm_weight = { min = -1, max = 1, log = true }\n", "[params] svm_weight: log = true needs min > 0, got min = -1"),
    ("[params]\nsvm_weight = { min = 1, max = 2, log = 'yes' }\n", "[params] svm_weight: log must be true or false, got a string"),
    ("[params]\nsvm_weight = { min = 1, max = 2, num = 0 }\n", "[params] svm_weight: num: must be an integer >= 1, got 0"),
    ("[params]\nsvm_weight = { min = 1, max = 2, num = 2.5 }\n", "[params] svm_weight: num: must be an integer >= 1, got 2.5"),
    ("[params]\nsvm_weight = { min = 1, max = 2, num = true }\n", "[params] svm_weight: num: must be an integer >= 1, got a boolean"),
]


@pytest.mark.parametrize(("doc", "expected"), ERRORS, ids=[e[1][:50] for e in ERRORS])
def test_file_errors(doc, expected):
    with pytest.raises(SweepFileError) as err:
        parse_sweep(doc, "sweep.toml")
    msg = str(err.value)
    assert msg.startswith("sweep.toml: "), msg
    assert expected in msg, msg
    assert "\n" not in msg


def test_syntax_error_has_line_and_column():
    with pytest.raises(SweepFileError, match=r"^s\.toml: invalid TOML: .*\(at line 3, column \d+\)$"):
        parse_sweep("[params]\nlam = 1\nsvm_weight = = 2\n", "s.toml")


def test_error_is_a_data_error():
    from jaxsal.datasets import DataError

    assert issubclass(SweepFileError, DataError) and issubclass(SweepFileError, ValueError)


def test_load_errors(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(SweepFileError, match=rf"^{re.escape(str(missing))}: cannot read the sweep file"):
        load_sweep(missing)
    with pytest.raises(SweepFileError, match=rf"^{re.escape(str(tmp_path))}: cannot read"):
        load_sweep(tmp_path)
    latin = tmp_path / "latin.toml"
    latin.write_bytes("[sweep]\nsequences = ['Caf\xe9']\n".encode("latin-1"))
    with pytest.raises(SweepFileError, match=rf"^{re.escape(str(latin))}: not UTF-8 text \(byte \d+\)$"):
        load_sweep(latin)
    bad = tmp_path / "bad.toml"
    bad.write_text("[params]\nlam = [\n", encoding="utf-8")
    with pytest.raises(SweepFileError, match=rf"^{re.escape(str(bad))}: invalid TOML"):
        load_sweep(bad)
    unknown = tmp_path / "sweep.toml"
    unknown.write_text("[params]\nsvm_wieght = [1, 2]\n", encoding="utf-8")
    with pytest.raises(SweepFileError, match=r"sweep\.toml: \[params\] svm_wieght: unknown parameter \(did you mean 'svm_weight'\?\)"):
        load_sweep(unknown)


def test_load_bom_and_str_path(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf[params]\nlam = [1, 2]\n")
    spec = load_sweep(str(f))
    assert spec.path == str(f) and spec.axes == {"lam": (1.0, 2.0)}


def test_parse_sweep_needs_str():
    with pytest.raises(TypeError):
        parse_sweep(b"[params]")


# --------------------------------------------------------------------------- fuzz


def _check_any(text: str) -> None:
    """parse_sweep gives a SweepSpec or raises SweepFileError; so do configurations / split_valid."""
    try:
        spec = parse_sweep(text, "fuzz.toml")
    except SweepFileError as e:
        assert str(e).startswith("fuzz.toml: ") and "\n" not in str(e)
        return
    assert isinstance(spec, SweepSpec)
    for random in (None, 3):
        try:
            configs = configurations(spec, random=random, seed=1)
        except SweepFileError as e:
            assert "\n" not in str(e)
            continue
        assert configs and all(isinstance(v, float) for c in configs for v in c.values())
        valid, bad = split_valid(configs)
        assert len(valid) + len(bad) == len(configs)
        for c in configs:
            describe(c)


FIELDS = list(TrackerParams._fields)
KEYS = st.one_of(
    st.sampled_from(FIELDS + ["mode", "particles", "tracker_seed", "batch", "sequences", "metric",
                              "min", "max", "num", "log", "sweep", "params", "lamda", "gama"]),
    st.text(min_size=1, max_size=8),
)
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -1.0, 0.5, 1e-9, 1e308]))
INTS = st.one_of(st.integers(-5, 8), st.sampled_from([10**6, 2**32, 2**64, 10**30]))


def _toml_str(s: str) -> str:
    """A TOML basic string (control characters escaped, the rest as is)."""
    body = "".join(f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else "\\" + c if c in '"\\' else c for c in s)
    return f'"{body}"'


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _toml_str(k)


def _toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


SCALARS = st.one_of(
    FLOATS.map(_toml_float),
    INTS.map(str),
    st.booleans().map(lambda b: "true" if b else "false"),
    st.sampled_from(list(TRACKER_MODES) + ["auc", "precision_20", "Girl", "", "ful"]).map(_toml_str),
    st.text(max_size=6).map(_toml_str),
    st.just("1979-05-27"),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
        st.dictionaries(st.sampled_from(["min", "max", "num", "log", "step"]), inner, max_size=4).map(
            lambda d: "{ " + ", ".join(f"{k} = {v}" for k, v in d.items()) + " }"),
    ),
    max_leaves=6,
)
RANGES = st.fixed_dictionaries(
    {"min": FLOATS.map(_toml_float), "max": FLOATS.map(_toml_float)},
    optional={"num": INTS.map(str), "log": st.booleans().map(lambda b: "true" if b else "false")},
).map(lambda d: "{ " + ", ".join(f"{k} = {v}" for k, v in d.items()) + " }")
ENTRIES = st.lists(st.tuples(KEYS, st.one_of(VALUES, RANGES)), max_size=6, unique_by=lambda kv: kv[0])
TABLE_NAMES = st.one_of(st.sampled_from(["sweep", "params", "params.svm_weight", "sweeps", "Params"]), KEYS)
TABLES = st.one_of(st.sampled_from(["params", "sweep"]), st.sampled_from(["params", "sweep"]), st.none(), TABLE_NAMES)
DOCUMENTS = st.lists(st.tuples(TABLES, ENTRIES), max_size=3).map(
    lambda tables: "\n".join(
        ("" if name is None else f"[{'.'.join(_toml_key(p) for p in name.split('.'))}]\n")
        + "".join(f"{_toml_key(k)} = {v}\n" for k, v in entries)
        for name, entries in tables))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=200))
def test_fuzz_arbitrary_text(text):
    _check_any(text)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(DOCUMENTS)
def test_fuzz_tomlish_documents(doc):
    _check_any(doc)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(FIELDS), st.one_of(VALUES, RANGES, FLOATS.map(_toml_float))),
                max_size=5, unique_by=lambda kv: kv[0]))
def test_fuzz_params_table(entries):
    _check_any("[params]\n" + "".join(f"{k} = {v}\n" for k, v in entries))


def test_deeply_nested_is_a_file_error():
    _check_any("[params]\nlam = " + "[" * 5000 + "]" * 5000 + "\n")
