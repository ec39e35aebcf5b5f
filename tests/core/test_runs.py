"""What every run shares: JSON without NaN/inf, the run folder's name, the creation stamp, the cache
folder and the version; and the option values written once in twinguard.verifier.core.options."""

import json
import math
import re
from datetime import UTC, datetime, timedelta
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from twinguard.verifier.core import options, risk
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.runs import CACHE_ENV, DEFAULT_OUT, cache_dir, json_safe, now, run_folder, version


def test_json_safe_writes_infinities_and_nan_as_strings():
    doc = {
        "a": float("inf"),
        "b": [float("-inf"), (1.5, float("nan"))],
        "c": {"d": np.float64("inf")},
        "e": 3,
        "f": "inf",
        "g": None,
        "h": True,
        "i": 0.25,
    }
    safe = json_safe(doc)
    assert safe == {
        "a": "inf",
        "b": ["-inf", [1.5, "nan"]],
        "c": {"d": "inf"},
        "e": 3,
        "f": "inf",
        "g": None,
        "h": True,
        "i": 0.25,
    }
    json.dumps(safe, allow_nan=False)  # strict JSON: raises on any float left infinite
    with pytest.raises(ValueError):
        json.dumps(doc, allow_nan=False)
    assert math.isinf(doc["a"])  # the input is not changed


def test_json_safe_keeps_finite_values_and_types():
    assert json_safe(1e308) == 1e308 and json_safe(-0.0) == 0.0
    assert json_safe((1, 2)) == [1, 2]
    assert json_safe([]) == [] and json_safe({}) == {}


def test_run_folder_is_named_after_kind_name_and_time():
    before = datetime.now().replace(microsecond=0)
    folder = run_folder("tiny", "verify")
    after = datetime.now()
    assert folder.parent == DEFAULT_OUT == Path("reports") / "out"
    m = re.fullmatch(r"verify-tiny-(\d{8}-\d{6})", folder.name)
    assert m, folder.name
    stamp = datetime.strptime(m.group(1), "%Y%m%d-%H%M%S")
    assert before <= stamp <= after


def test_run_folder_without_a_kind_has_no_prefix():
    assert re.fullmatch(r"paper-\d{8}-\d{6}", run_folder("paper").name)
    assert re.fullmatch(r"paper-\d{8}-\d{6}", run_folder("paper", None).name)


def test_now_is_utc_to_the_second():
    stamp = now()
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", stamp), stamp
    assert abs(datetime.fromisoformat(stamp) - datetime.now(UTC)) < timedelta(seconds=5)


def test_cache_dir_honours_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    assert cache_dir() == tmp_path / "cache"
    monkeypatch.setenv(CACHE_ENV, "~/somewhere")
    assert cache_dir() == Path.home() / "somewhere"


@pytest.mark.parametrize("value", [None, ""])
def test_cache_dir_defaults_to_the_user_cache(monkeypatch, value):
    if value is None:
        monkeypatch.delenv(CACHE_ENV, raising=False)
    else:
        monkeypatch.setenv(CACHE_ENV, value)
    assert cache_dir() == Path.home() / ".cache" / "twinguard"


def test_cache_env_name():
    assert CACHE_ENV == "TWINGUARD_CACHE"


def test_version_is_the_installed_packages():
    try:
        expected = metadata.version("twinguard")
    except metadata.PackageNotFoundError:
        expected = "0+unknown"
    assert version() == expected


# -- option values ----------------------------------------------------------------------------


def test_every_risk_measure_is_an_estimator_of_risk():
    d = risk.Beta(2, 20)
    values = {
        m: risk.estimate(d, m, alpha=options.DEFAULT_ALPHA, epsilon=options.DEFAULT_EPSILON)
        for m in options.RISK_MEASURES
    }
    assert all(0.0 <= v <= 1.0 for v in values.values())
    assert values["mean"] <= values["cvar"] <= values["worst"]
    assert options.ESTIMATORS == options.RISK_MEASURES + ("fixed", options.ROBUST)
    with pytest.raises(UsageError, match="unknown estimator"):
        risk.estimate(d, "fixed")  # fixed is not a risk measure: it needs a value


def test_option_values_and_defaults():
    assert options.MODES == ("penalty", "constrained")
    assert options.SENSING == ("exact", "strain")
    assert options.ENGINES == ("numpy", "pgmpy")
    assert 0 < options.DEFAULT_ALPHA <= 1 and 0 < options.DEFAULT_EPSILON <= 1
    assert 0 <= options.DEFAULT_THRESHOLD <= 1 and 0 < options.DEFAULT_PRECISION < 1
    assert len(set(options.ESTIMATORS)) == len(options.ESTIMATORS)
