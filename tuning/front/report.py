"""A self-contained interactive HTML report of a Pareto front (plotly, JS embedded, offline).

The page shows the front in 3-D and pairwise, hover gives a candidate's parameters, clicking a
point shows that candidate's step responses for every scenario and its parameters; objective
range filters and a "copy params" button help the choice. Everything the page shows is also in
``window.mptscReport`` (front rows, decimated traces) so tests can compare it with the archive.

Size: the page stays one offline file, but compact. plotly.js and the data are gzip-compressed
and base64-encoded (the browser inflates them with ``DecompressionStream``, Chromium 80+,
Firefox 113+, Safari 16.4+); traces are float32 arrays, decoded only when a member is shown;
time axes and references shared by all members are stored once per scenario. The default job
(17 front members, 4 scenarios) went from 6.4 MB to about 2 MB; 115 members about 3 MB.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from tuning.front.inspect import front_view
from tuning.front.run_reader import RunReader

#: Samples kept per scenario trace (evenly strided) to keep the file small.
MAX_TRACE_POINTS = 400

#: Objective columns of front.csv, their labels in the report.
OBJECTIVES = {
    "rise_time_s": "rise time [s]",
    "settling_time_s": "settling time [s]",
    "overshoot_pct": "overshoot [%]",
}


def decimation_indices(n: int, max_points: int = MAX_TRACE_POINTS) -> np.ndarray:
    """Evenly strided sample indices (always including the last) for a trace of n samples."""
    if n <= max_points:
        return np.arange(n)
    stride = int(np.ceil(n / max_points))
    idx = np.arange(0, n, stride)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def decimate_trace(trace: Mapping[str, np.ndarray]) -> dict[str, list[float]]:
    """Decimate every array of one scenario trace (all of equal length n) with the same indices."""
    lengths = {np.asarray(v).shape[0] for v in trace.values()}
    if len(lengths) != 1:
        raise ValueError(f"trace: arrays of different lengths {sorted(lengths)}")
    idx = decimation_indices(lengths.pop())
    return {k: np.asarray(v, dtype=float)[idx].tolist() for k, v in trace.items()}


#: Trace signals shared by every member when equal (stored once per scenario).
SHARED_SIGNALS = ("t", "x_ref")


def _pack(values: npt.ArrayLike) -> str:
    """float32 little-endian bytes of *values* as base64 (the page decodes it to a Float32Array)."""
    return base64.b64encode(np.asarray(values, dtype="<f4").tobytes()).decode("ascii")


def _gzip_b64(data: bytes) -> str:
    return base64.b64encode(gzip.compress(data, 9, mtime=0)).decode("ascii")


def pack_traces(traces: Mapping[str, Mapping[str, Mapping[str, np.ndarray]]]) -> dict:
    """Decimated traces as ``{"shared": {scenario: {signal: b64}}, "members": {id: {scenario:
    {signal: b64}}}}``: a signal of :data:`SHARED_SIGNALS` that is equal for every member that
    has the scenario is stored once under ``shared``, everything else per member."""
    decimated = {cid: {sc: decimate_trace(tr) for sc, tr in per.items()} for cid, per in traces.items()}
    shared: dict[str, dict[str, str]] = {}
    scenarios = {sc for per in decimated.values() for sc in per}
    for sc in sorted(scenarios):
        having = [per[sc] for per in decimated.values() if sc in per]
        for signal in SHARED_SIGNALS:
            first = having[0].get(signal)
            if first is not None and all(tr.get(signal) == first for tr in having[1:]):
                shared.setdefault(sc, {})[signal] = _pack(first)
    members = {
        cid: {sc: {k: _pack(v) for k, v in tr.items() if k not in shared.get(sc, {})} for sc, tr in per.items()}
        for cid, per in decimated.items()
    }
    return {"shared": shared, "members": members}


def build_report(
    title: str,
    front: Sequence[Mapping[str, Any]],
    variables: Sequence[str],
    traces: Mapping[str, Mapping[str, Mapping[str, np.ndarray]]],
    meta: Mapping[str, object] | None = None,
) -> str:
    """Return the HTML page.

    Args:
        title: run name shown as the heading.
        front: rows of front.csv (``id``, the decision variables, the objective columns).
        variables: names of the decision variables, in display order.
        traces: ``{id: {scenario: {"t": (n,), "x_ref": (n,), "x1": (n,), "u": (n,)}}}``; ids
            without traces show "no trace stored".
        meta: extra facts shown in the header (hypervolume, reference point, config hash, ...).
    """
    import plotly.offline

    rows = []
    for row in front:
        entry: dict[str, str | float] = {"id": str(row["id"])}
        for name in (*variables, *OBJECTIVES):
            entry[name] = float(row[name])
        rows.append(entry)
    data: dict[str, Any] = {
        "title": title,
        "variables": list(variables),
        "objectives": OBJECTIVES,
        "front": rows,
        "traces": pack_traces(traces),
        "meta": dict(meta or {}),
    }
    payload = _gzip_b64(json.dumps(data, allow_nan=False).encode())
    meta_html = "".join(
        f"<li><b>{html.escape(str(k))}</b>: {html.escape(str(v))}</li>" for k, v in data["meta"].items()
    )
    return _TEMPLATE.format(
        title=html.escape(title),
        meta=meta_html,
        plotly_js=_gzip_b64(plotly.offline.get_plotlyjs().encode()),
        payload=payload,
        script=_SCRIPT,
    )


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>mptsc front: {title}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }}
.row {{ display: flex; flex-wrap: wrap; gap: 1em; }}
.plot {{ width: 420px; height: 360px; }}
#pareto3d {{ width: 640px; height: 480px; }}
#steps {{ width: 900px; height: 520px; }}
#params {{ background: #f4f4f4; padding: .5em; white-space: pre; font-family: monospace; }}
fieldset {{ display: inline-block; }}
</style>
</head><body>
<h1>Pareto front: {title}</h1>
<ul id="meta">{meta}</ul>
<fieldset id="filters"><legend>filter by objective range</legend></fieldset>
<p>Front members shown: <span id="shown-count"></span></p>
<div class="row"><div id="pareto3d"></div></div>
<div class="row"><div id="pair-0-1" class="plot"></div><div id="pair-0-2" class="plot"></div>
<div id="pair-1-2" class="plot"></div></div>
<h2>Selected candidate: <span id="selected-id">none (click a point)</span></h2>
<div id="params"></div>
<button id="copy-params" disabled>copy params</button> <span id="copy-status"></span>
<div id="steps"></div>
<script id="plotly-gz" type="application/octet-stream">{plotly_js}</script>
<script id="report-data" type="application/octet-stream">{payload}</script>
<script>{script}</script>
</body></html>
"""

_SCRIPT = r"""
async function inflate(id) {
  const text = document.getElementById(id).textContent.trim();
  const bytes = Uint8Array.from(atob(text), c => c.charCodeAt(0));
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('gzip'));
  return await new Response(stream).text();
}
function floats(b64) {
  const bytes = Uint8Array.from(atob(b64), c => c.charCodeAt(0));
  return Array.from(new Float32Array(bytes.buffer));
}
(async function () {
  const lib = document.createElement('script');
  lib.textContent = await inflate('plotly-gz');
  document.head.appendChild(lib);
  const data = JSON.parse(await inflate('report-data'));
  function tracesOf(id) {  // {scenario: {signal: number[]}}, decoded on demand
    const per = data.traces.members[id];
    if (!per) return null;
    const out = {};
    Object.keys(per).forEach(sc => {
      const packed = Object.assign({}, data.traces.shared[sc] || {}, per[sc]);
      out[sc] = {};
      Object.keys(packed).forEach(k => { out[sc][k] = floats(packed[k]); });
    });
    return out;
  }
  const objectives = Object.keys(data.objectives);
  const labels = data.objectives;
  const limits = {};
  objectives.forEach(o => { limits[o] = [-Infinity, Infinity]; });
  let selected = null;

  function visible() {
    return data.front.filter(r => objectives.every(o => r[o] >= limits[o][0] && r[o] <= limits[o][1]));
  }
  function hover(r) {
    return [r.id].concat(data.variables.map(v => v + ' = ' + r[v].toPrecision(5)))
      .concat(objectives.map(o => labels[o] + ' = ' + r[o].toPrecision(5))).join('<br>');
  }
  function draw() {
    const rows = visible();
    document.getElementById('shown-count').textContent = rows.length + ' of ' + data.front.length;
    const ids = rows.map(r => r.id);
    const text = rows.map(hover);
    const color = rows.map(r => r.id === selected ? 'crimson' : 'steelblue');
    Plotly.react('pareto3d', [{
      type: 'scatter3d', mode: 'markers', x: rows.map(r => r[objectives[0]]),
      y: rows.map(r => r[objectives[1]]), z: rows.map(r => r[objectives[2]]),
      customdata: ids, text: text, hoverinfo: 'text', marker: {size: 5, color: color}
    }], {margin: {l: 0, r: 0, t: 30, b: 0}, title: {text: 'front (3-D)'},
        scene: {xaxis: {title: {text: labels[objectives[0]]}}, yaxis: {title: {text: labels[objectives[1]]}},
                zaxis: {title: {text: labels[objectives[2]]}}}});
    [[0, 1], [0, 2], [1, 2]].forEach(([a, b]) => {
      Plotly.react('pair-' + a + '-' + b, [{
        type: 'scatter', mode: 'markers', x: rows.map(r => r[objectives[a]]),
        y: rows.map(r => r[objectives[b]]), customdata: ids, text: text, hoverinfo: 'text',
        marker: {size: 9, color: color}
      }], {margin: {l: 60, r: 10, t: 10, b: 50}, hovermode: 'closest',
          xaxis: {title: {text: labels[objectives[a]]}}, yaxis: {title: {text: labels[objectives[b]]}}});
    });
  }
  function paramsText(r) {
    return '[params]\n' + data.variables.map(v => v + ' = ' + r[v]).join('\n')
      + '\n\n[provenance]\nid = "' + r.id + '"\n';
  }
  function show(id) {
    const r = data.front.find(x => x.id === id);
    if (!r) return;
    selected = id;
    document.getElementById('selected-id').textContent = id;
    document.getElementById('params').textContent = paramsText(r);
    document.getElementById('copy-params').disabled = false;
    const per = tracesOf(id);
    const traces = [];
    if (per) {
      Object.keys(per).forEach((scenario, k) => {
        const tr = per[scenario];
        traces.push({type: 'scatter', mode: 'lines', name: scenario + ' x1', x: tr.t, y: tr.x1,
                     meta: {scenario: scenario, signal: 'x1'}});
        traces.push({type: 'scatter', mode: 'lines', name: scenario + ' x_ref', x: tr.t, y: tr.x_ref,
                     line: {dash: 'dot'}, meta: {scenario: scenario, signal: 'x_ref'}});
        if (tr.u) traces.push({type: 'scatter', mode: 'lines', name: scenario + ' u', x: tr.t, y: tr.u,
                     yaxis: 'y2', line: {width: 1}, meta: {scenario: scenario, signal: 'u'}});
      });
    }
    Plotly.react('steps', traces, {title: {text: per ? 'step responses of ' + id : 'no trace stored for ' + id},
      xaxis: {title: {text: 't [s]'}}, yaxis: {title: {text: 'position [%]'}, domain: [0.4, 1]},
      yaxis2: {title: {text: 'u [%]'}, domain: [0, 0.3]}, margin: {t: 40}});
    draw();
  }
  objectives.forEach(o => {
    const values = data.front.map(r => r[o]);
    const box = document.getElementById('filters');
    const label = document.createElement('label');
    label.innerHTML = labels[o] + ' from <input type="number" step="any" id="min-' + o + '" value="' +
      Math.min(...values) + '"> to <input type="number" step="any" id="max-' + o + '" value="' +
      Math.max(...values) + '"> ';
    box.appendChild(label);
  });
  objectives.forEach(o => ['min', 'max'].forEach((side, k) => {
    document.getElementById(side + '-' + o).addEventListener('input', e => {
      const v = parseFloat(e.target.value);
      limits[o][k] = isNaN(v) ? (k ? Infinity : -Infinity) : v;
      draw();
    });
  }));
  document.getElementById('copy-params').addEventListener('click', () => {
    const text = document.getElementById('params').textContent;
    const done = () => { document.getElementById('copy-status').textContent = 'copied'; };
    if (navigator.clipboard && window.isSecureContext) {
      navigator.clipboard.writeText(text).then(done, () => fallback(text, done));
    } else { fallback(text, done); }
  });
  function fallback(text, done) {
    const area = document.createElement('textarea');
    area.value = text; document.body.appendChild(area); area.select();
    try { document.execCommand('copy'); } catch (e) {}
    document.body.removeChild(area); done();
  }
  draw();
  ['pareto3d', 'pair-0-1', 'pair-0-2', 'pair-1-2'].forEach(id => {
    document.getElementById(id).on('plotly_click', ev => {
      if (ev.points && ev.points.length) show(ev.points[0].customdata);
    });
  });
  window.mptscReport = {data: data, show: show, visible: visible, traces: tracesOf};
})();
"""


def report_from_run(reader: RunReader) -> str:
    """The report of a run directory (a :class:`tuning.front.run_reader.RunReader`): its current
    front, the stored traces of the front members, the hypervolume and reference point."""
    view = front_view(reader)
    archive = reader.archive()
    traces = {}
    for row in view.rows:
        trace = reader.trace(str(row["id"]))
        if trace is not None:
            traces[str(row["id"])] = {
                name: {k: tr[k] for k in ("t", "x_ref", "x1", "u")} for name, tr in trace.items()
            }
    meta = {"evaluations": view.n_evaluations, "front size": len(view.rows),
            "hypervolume": view.hypervolume, "reference point": view.reference_point,
            "knee": view.knee_id, "config sha256": reader.config_sha256()}
    return build_report(reader.name, view.rows, list(archive.var_names), traces, meta)
