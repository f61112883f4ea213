"""Per-episode results as tables: ``to_pandas`` (a ``pandas.DataFrame``) and ``to_arrow`` (a
``pyarrow.Table``), one row per episode.

They take what ``raco_py`` returns:

- a score result, ``Dataset.score(...)`` or one of ``Runtime.evaluate(...)["scores"]``: its
  ``episodes`` records, one row each, columns named as the record's keys (``episode_id``
  first, then ``assoc_distance_m``, ..., ``ne_m``, ..., ``sr``, ...);
- an evaluate result, ``Runtime.evaluate(...)``: one row per episode with ``episode_id`` and
  the columns of each of its scores, prefixed with the score's name and a dot
  (``base.ne_m``, ``variant.sr``, ``variant_rule.sr``, ...); with ``return_runs=True`` also
  the runs' columns (``base.run.path_length_m``, ``variant.run.handoff``, ...);
- a list of ``Runtime.run(...)`` dicts: one row per run.

Nested dicts become dotted columns (a run's ``pre`` → ``pre.triggered``, ``pre.rho``, ...);
lists (points, trajectories) stay one cell each. Values are the dict's: booleans stay booleans,
and a column with None in it keeps it as a null (pandas: ``pd.NA`` in the nullable
``Int64`` / ``Float64`` / ``boolean`` dtypes, or None in an ``object`` column; arrow: a null). The result's ``meta`` and ``aggregate`` go
along as ``DataFrame.attrs["meta"]`` / ``attrs["aggregate"]`` (an evaluate result:
``attrs["aggregate"]`` is ``{score: aggregate}``), and in the arrow schema's metadata as JSON
under ``b"raco_py.meta"`` / ``b"raco_py.aggregate"``.

Units: rates are fractions in [0, 1], never percent; ``NE`` and every ``*_m`` are metres.
``METRIC_KEYS`` maps each aggregate metric to its per-episode column; the mean of that column
is the aggregate's ``mean``.

pandas and pyarrow are optional: ``import raco_py`` imports neither, and each function raises
``ImportError`` saying what to install when its package is missing.

>>> import raco_py
>>> ds = raco_py.Dataset.embedded(scale=0.03)
>>> mine = {e["episode_id"]: [e["start_xyz"], e["target_xyz"]] for e in ds.episodes("val_seen")}
>>> r = ds.score("val_seen", mine, bootstrap=10)
>>> df = raco_py.to_pandas(r)
>>> len(df) == len(r["episodes"]), df.columns[0], float(df.loc[0, "ne_m"])
(True, 'episode_id', 0.0)
>>> float(df["sr"].mean()) == r["aggregate"]["SR"]["mean"]
True
>>> raco_py.to_arrow(r).num_rows
74
"""

from __future__ import annotations

import json
from typing import Any, Mapping, Sequence, Union

__all__ = ["METRIC_KEYS", "METRIC_UNITS", "to_arrow", "to_pandas"]

#: Aggregate metric name (the key of ``aggregate`` and of ``per_type[...]["means"]``) → the
#: key of the same metric in each episode record. Two differ in more than case: ``NE`` is
#: ``ne_m`` (metres) and ``Zone-SR`` is ``zone``.
METRIC_KEYS: dict[str, str] = {
    "NE": "ne_m",
    "SR": "sr",
    "OSR": "osr",
    "SPL": "spl",
    "Zone-SR": "zone",
    "OSA": "osa",
    "ISR": "isr",
    "FVR": "fvr",
    "Visible": "visible",
    "VISR": "visr",
}

#: The unit of each aggregate metric's ``mean`` and ``ci95``: ``"m"`` (metres) or
#: ``"fraction"`` (a rate in [0, 1]; tables print it ×100 as percent, results never do).
METRIC_UNITS: dict[str, str] = {name: ("m" if name == "NE" else "fraction") for name in METRIC_KEYS}

Result = Union[Mapping[str, Any], Sequence[Mapping[str, Any]]]


def _require(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"raco_py.to_{'pandas' if module == 'pandas' else 'arrow'} needs {module}, which is "
            f"not installed: pip install {module}"
        ) from exc


def _flatten(record: Mapping[str, Any], prefix: str, out: dict[str, Any]) -> None:
    for key, value in record.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            _flatten(value, f"{name}.", out)
        else:
            out[name] = value


def _rows(records: Sequence[Any], what: str) -> list[dict[str, Any]]:
    rows = []
    for i, rec in enumerate(records):
        if not isinstance(rec, Mapping):
            raise TypeError(f"{what}[{i}]: expected a dict, got {type(rec).__name__}")
        row: dict[str, Any] = {}
        _flatten(rec, "", row)
        rows.append(row)
    return rows


def _score_episodes(score: Any, what: str) -> Sequence[Any]:
    if not isinstance(score, Mapping) or not isinstance(score.get("episodes"), list):
        raise TypeError(f"{what}: expected a score result with an `episodes` list")
    episodes: Sequence[Any] = score["episodes"]
    return episodes


def _table(result: Result) -> tuple[list[str], list[dict[str, Any]], dict[str, Any]]:
    """Column names (in order), rows, and what goes along (meta, aggregate)."""
    if isinstance(result, Mapping) and "scores" in result:
        return _evaluate_table(result)
    if isinstance(result, Mapping):
        if "episodes" not in result:
            raise TypeError(
                "to_pandas/to_arrow: expected a Dataset.score or Runtime.evaluate result (a dict "
                "with `episodes` or `scores`) or a list of Runtime.run() dicts; got a dict with "
                f"keys {sorted(result)[:8]}"
            )
        rows = _rows(_score_episodes(result, "result"), "result['episodes']")
        extra = {"meta": result.get("meta"), "aggregate": result.get("aggregate")}
        return _columns(rows), rows, extra
    if isinstance(result, (str, bytes)) or not isinstance(result, Sequence):
        raise TypeError(
            "to_pandas/to_arrow: expected a Dataset.score or Runtime.evaluate result or a list of "
            f"Runtime.run() dicts, got {type(result).__name__}"
        )
    rows = _rows(result, "runs")
    return _columns(rows), rows, {}


def _evaluate_table(result: Mapping[str, Any]) -> tuple[list[str], list[dict[str, Any]], dict[str, Any]]:
    scores = result["scores"]
    if not isinstance(scores, Mapping):
        raise TypeError("result['scores']: expected a dict of score results")
    parts: list[tuple[str, list[dict[str, Any]]]] = []
    for name, score in scores.items():
        parts.append((name, _rows(_score_episodes(score, f"result['scores'][{name!r}]"),
                                  f"result['scores'][{name!r}]['episodes']")))
    runs = result.get("runs")
    if isinstance(runs, Mapping):
        for name, run in runs.items():
            parts.append((f"{name}.run", _rows(run, f"result['runs'][{name!r}]")))
    ids = [row.get("episode_id") for row in parts[0][1]] if parts else []
    rows: list[dict[str, Any]] = [{"episode_id": i} for i in ids]
    for name, part in parts:
        got = [row.get("episode_id") for row in part]
        if got != ids:
            raise ValueError(
                f"{name}: its episodes are not those of {parts[0][0]} in the same order"
            )
        for row, rec in zip(rows, part):
            for key, value in rec.items():
                if key != "episode_id":
                    row[f"{name}.{key}"] = value
    extra = {
        "meta": result.get("meta"),
        "aggregate": {name: s.get("aggregate") for name, s in scores.items()},
    }
    return _columns(rows), rows, extra


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    """Every key of the rows, ``episode_id`` first, the others in the order met."""
    seen: dict[str, None] = {}
    for row in rows:
        for key in row:
            seen.setdefault(key, None)
    return sorted(seen, key=lambda c: c != "episode_id")


def _pandas_column(pd: Any, values: list[Any]) -> Any:
    present = [v for v in values if v is not None]
    if len(present) < len(values) and present:
        if all(isinstance(v, bool) for v in present):
            return pd.array(values, dtype="boolean")
        if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            return pd.array(values, dtype="Int64")
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            return pd.array(values, dtype="Float64")
        return pd.Series(values, dtype=object)
    if present and all(isinstance(v, (list, tuple)) for v in present):
        return pd.Series(values, dtype=object)
    return values


def to_pandas(result: Result) -> Any:
    """One row per episode of a score result, an evaluate result or a list of ``run()`` dicts
    (see the module's docstring); ``attrs`` holds the result's ``meta`` and ``aggregate``.
    Needs pandas (``pip install pandas``). Typed ``Any``: pandas ships no type information
    (with pandas-stubs, annotate the result as ``pandas.DataFrame``)."""
    pd = _require("pandas")
    columns, rows, extra = _table(result)
    data = {c: _pandas_column(pd, [row.get(c) for row in rows]) for c in columns}
    df = pd.DataFrame(data, columns=columns)
    for key, value in extra.items():
        if value is not None:
            df.attrs[key] = value
    return df


def to_arrow(result: Result) -> Any:
    """One row per episode of a score result, an evaluate result or a list of ``run()`` dicts
    (see the module's docstring); the schema's metadata holds the result's ``meta`` and
    ``aggregate`` as JSON. Needs pyarrow (``pip install pyarrow``). Typed ``Any`` (a
    ``pyarrow.Table``): pyarrow ships no type information."""
    pa = _require("pyarrow")
    columns, rows, extra = _table(result)
    arrays = [pa.array([row.get(c) for row in rows]) for c in columns]
    metadata = {
        f"raco_py.{key}".encode(): json.dumps(value, sort_keys=True).encode()
        for key, value in extra.items()
        if value is not None
    }
    return pa.Table.from_arrays(arrays, names=columns, metadata=metadata or None)
