"""The Simulink-ready C API (``mptsc export --format c-header --simulink``, :mod:`mptsc.simulink`):
``PREFIX_init`` / ``PREFIX_update`` compiled with gcc over the exported header replay what the
float32 reference (``mptsc.c_mirror.LoopMirror``, EXPORT precision) applies, bit for bit; two
instances in one program do not interfere; the Legacy Code Tool script names the files and the
functions the C code defines; bad options are one-line errors naming the option."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from mptsc import c_mirror
from mptsc.export import c_header
from mptsc.simulink import check_simulink_prefix, simulink_files, state_words
from tests.mptsc.test_export import GCC, LOOP_CASES, PARAMS, _valve_loop
from tests.tuning.tune_helpers import REPO, mptsc

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
F32 = np.float32


_LOOPS: dict[str, tuple] = {}


def _loop(case: str) -> tuple:
    """A shipped valve loop (``tests.mptsc.test_export.LOOP_CASES``) with the export tests'
    parameters: its validation scenarios, the closed-loop batch, loop constants and tables (cached)."""
    if case not in _LOOPS:
        _, scenarios, batch, _, const, tset = _valve_loop(case)
        _LOOPS[case] = (scenarios, batch, const, tset)
    return _LOOPS[case]


@pytest.fixture(scope="module")
def loop():
    """The default job's loop (valve_sim.toml: two local models, adaptive set, moved bounds)."""
    return _loop("two-models")


def _write(tmp_path, const, tset, prefix="knee"):
    (tmp_path / f"{prefix}.h").write_text(c_header(tset, prefix, {"test": True}, const))
    files = simulink_files(f"{prefix}.h", prefix, const, tset.models[0], "test")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return files


def _build(tmp_path, main: str, prefix="knee"):
    (tmp_path / "main.c").write_text(f'#include <stdio.h>\n#include <stdlib.h>\n#include "{prefix}_simulink.h"\n'
                                     + main)
    exe = tmp_path / "main"
    subprocess.run([*GCC, "-o", str(exe), str(tmp_path / "main.c"), str(tmp_path / f"{prefix}_simulink.c"), "-lm"],
                   check=True)
    return exe


def _recorded(scenarios, batch) -> list[tuple[np.ndarray, float]]:
    """What the controller was fed in the closed loop, per scenario: measured x1 (n,) and x_ref (float32)."""
    return [(batch.y[0, s, : int(batch.n_steps[s])].astype(F32), float(F32(sc.target)))
            for s, sc in enumerate(scenarios)]


def _mirror_replay(const, tset, y: np.ndarray, ref: float) -> list[tuple[float, int, int]]:
    """The float32 reference begun as PREFIX_init begins (x_op held by u_op): (u, model, index) per sample."""
    mirror = c_mirror.LoopMirror(const, tset.models, c_mirror.EXPORT)
    mirror.begin(float(mirror.x_op), float(mirror.u_op))
    out = []
    for v in y:
        u = mirror.step(float(v), ref)
        out.append((float(u), mirror.model, mirror.index))
    return out


def _feed(y: np.ndarray, ref: float) -> list[str]:
    return [f"{y.size}"] + [f"{float(v).hex()} {float(F32(ref)).hex()}" for v in y]


REPLAY_MAIN = """int main(void) {
  knee_state_t s; float work[KNEE_STATE_WORDS], x1, ref; int n, j;
  if (sizeof(knee_state_t) != sizeof(float) * KNEE_STATE_WORDS) return 3;
  while (scanf("%d", &n) == 1) {
    if (knee_init(&s) != 0) return 2;
    knee_init_words(work);
    for (j = 0; j < n && scanf("%a %a", &x1, &ref) == 2; ++j) {
      float u = knee_update(&s, x1, ref), uw = knee_update_words(work, x1, ref);
      printf("%a %d %d %a\\n", (double)u, s.loop.model, s.loop.index, (double)uw);
    }
  }
  return 0;
}
"""


@needs_gcc
@pytest.mark.parametrize("case", list(LOOP_CASES))
def test_update_replays_the_float32_reference_bit_for_bit(tmp_path, case):
    """The controller inputs recorded in the closed loop (every validation sample of two scenarios;
    the default job, and one model on a linear fine grid), replayed open loop through PREFIX_init /
    PREFIX_update: the same float32 input, model and candidate as the mirror at every sample; the
    words form (a Simulink work vector) gives the same inputs; many candidates are chosen and, with
    two local models, both serve (not vacuous)."""
    scenarios, batch, const, tset = _loop(case)
    files = _write(tmp_path, const, tset)
    first = tset.models[0]
    assert files.words == state_words({"MPTSC_PC": 4, "MPTSC_PO": 4, "MPTSC_NP": first.gamma.shape[0],
                                       "MPTSC_NU": first.inputs.size, "MPTSC_M": first.factor.shape[0],
                                       "MPTSC_N_MODELS": tset.n_models}) + 1
    exe = _build(tmp_path, REPLAY_MAIN)
    lines, want = [], []
    for y, ref in _recorded(scenarios, batch):
        lines += _feed(y, ref)
        want += _mirror_replay(const, tset, y, ref)
    out = subprocess.run([str(exe)], input="\n".join(lines), capture_output=True, text=True, check=True).stdout
    rows = [ln.split() for ln in out.splitlines()]
    got = [(float.fromhex(u), int(m), int(i)) for u, m, i, _ in rows]
    assert len(got) == len(want) == int(batch.n_steps[:2].sum())
    assert got == want
    assert [float.fromhex(r[3]) for r in rows] == [g[0] for g in got]
    assert len({g[2] for g in got}) > 5 and {g[1] for g in got} == set(range(tset.n_models))


TWO_MAIN = """int main(int argc, char **argv) {
  /* argv[1]: "a" runs A alone, "b" B alone, "ab" both interleaved sample by sample */
  knee_state_t a, b; float ya, ra, yb, rb, u; int n, j;
  const char *mode = argc > 1 ? argv[1] : "ab";
  if (scanf("%d", &n) != 1 || knee_init(&a) != 0 || knee_init(&b) != 0) return 2;
  for (j = 0; j < n && scanf("%a %a %a %a", &ya, &ra, &yb, &rb) == 4; ++j) {
    if (mode[0] == 'a') { u = knee_update(&a, ya, ra); printf("a %a %d\\n", (double)u, a.loop.index); }
    if (mode[0] == 'b' || mode[1] == 'b') {
      u = knee_update(&b, yb, rb); printf("b %a %d\\n", (double)u, b.loop.index);
    }
  }
  return 0;
}
"""


@needs_gcc
def test_two_instances_in_one_program_do_not_interfere(tmp_path, loop):
    """Two controllers in one program, stepped in turn on different recordings, give what each
    gives alone; the two sequences differ (the test would see a shared state)."""
    scenarios, batch, const, tset = loop
    _write(tmp_path, const, tset)
    exe = _build(tmp_path, TWO_MAIN)
    (ya, ra), (yb, rb) = _recorded(scenarios, batch)
    n = min(ya.size, yb.size)
    text = "\n".join([str(n)] + [" ".join(float(v).hex() for v in (ya[k], F32(ra), yb[k], F32(rb)))
                                 for k in range(n)])

    def run(mode: str) -> list[str]:
        return subprocess.run([str(exe), mode], input=text, capture_output=True, text=True,
                              check=True).stdout.splitlines()

    both, alone_a, alone_b = run("ab"), run("a"), run("b")
    assert len(alone_a) == len(alone_b) == n and len(both) == 2 * n
    assert both[0::2] == alone_a and both[1::2] == alone_b
    assert alone_a != [line.replace("b ", "a ", 1) for line in alone_b]
    assert [(float.fromhex(ln.split()[1]), int(ln.split()[2])) for ln in alone_a] == \
        [(u, i) for u, _, i in _mirror_replay(const, tset, ya[:n], ra)]


def _matlab_statements(script: str) -> list[str]:
    """The script's statements (comments and blank lines left out), each checked to be closed:
    balanced single-quoted strings ('' inside a string is a quote), brackets and braces."""
    statements = []
    for line in script.splitlines():
        code = line.strip()
        if not code or code.startswith("%"):
            continue
        bare = re.sub(r"'(?:[^']|'')*'", "''", code)
        assert "'" not in bare.replace("''", ""), line
        for pair in ("()", "[]", "{}"):
            assert bare.count(pair[0]) == bare.count(pair[1]), line
        statements.append(code)
    return statements


def test_lct_script_names_the_files_and_functions_the_c_defines(tmp_path, loop):
    """The .m is a Legacy Code Tool definition (legacy_code('initialize'), the spec fields of
    the LCT docs: InitializeConditionsFcnSpec, OutputFcnSpec with single y1 = f(work1, u1, u2),
    HeaderFiles, SourceFiles, SampleTime [dt 0]) that names the files written beside it and the
    functions their C code defines with those argument types; its names are MATLAB names."""
    _, _, const, tset = loop
    files = _write(tmp_path, const, tset)
    script = (tmp_path / files.script_name).read_text()
    statements = _matlab_statements(script)
    assert statements[1] == "def = legacy_code('initialize');"
    fields = dict(re.fullmatch(r"def\.([\w.]+) = (.*);", s).groups() for s in statements if s.startswith("def."))
    assert fields["SFunctionName"] == "'knee_sfun'" and re.fullmatch(r"[A-Za-z]\w{0,62}", "knee_sfun")
    assert fields["HeaderFiles"] == "{'knee_simulink.h'}" and fields["SourceFiles"] == "{'knee_simulink.c'}"
    assert fields["IncPaths"] == fields["SrcPaths"] == "{here}" and fields["Options.language"] == "'C'"
    assert fields["SampleTime"] == f"[{float(const.dt)!r} 0]"
    n = files.words
    assert fields["InitializeConditionsFcnSpec"] == f"'knee_init_words(single work1[{n}])'"
    assert fields["OutputFcnSpec"] == f"'single y1 = knee_update_words(single work1[{n}], single u1, single u2)'"
    source = (tmp_path / "knee_simulink.c").read_text()
    assert "void knee_init_words(float *work)\n" in source
    assert "float knee_update_words(float *work, float x1, float x_ref)\n" in source
    header = (tmp_path / "knee_simulink.h").read_text()
    assert '#include "knee.h"' in header and f"#define KNEE_STATE_WORDS {n}" in header
    for name in ("HeaderFiles", "SourceFiles"):
        assert (tmp_path / fields[name].strip("{}'")).is_file()
    for step in ("sfcn_cmex_generate", "compile", "sfcn_tlc_generate", "slblock_generate"):
        assert any(s.startswith(f"legacy_code('{step}', def") for s in statements), step
    assert re.fullmatch(r"[A-Za-z]\w*", files.script_name.removesuffix(".m"))
    # the wrapper is thin: no controller code of its own, only the header's entry points
    assert "knee_begin(&s->loop, knee_loop.x_op, knee_loop.u_op)" in source
    assert "knee_sample(&s->loop, x1, x_ref)" in source
    assert not re.search(r"\bfor\b|\bwhile\b|mptsc_select|mptsc_loop_step", source)


def test_bad_prefixes_are_refused_by_name():
    for prefix, what in (("_k", "not a MATLAB name"), ("9k", "not a MATLAB name"), ("k" * 60, "63 characters"),
                         ("mptsc_candidates", "mptsc_candidates_init")):
        with pytest.raises(ValueError, match=f"^--prefix: .*{what}"):
            check_simulink_prefix(prefix)
    check_simulink_prefix("knee")


def test_cli_errors_name_the_option(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("[params]\n" + "".join(f"{k} = {v!r}\n" for k, v in PARAMS.items()))
    bad = mptsc("export", params, "--format", "json", "--simulink")
    assert bad.returncode == 1 and bad.stderr.strip() == "error: --simulink: needs --format c-header, not json"
    bad = mptsc("export", params, "--simulink", "--prefix", "_k", "--config", REPO / "configs" / "valve_sim.toml")
    assert bad.returncode == 1 and bad.stderr.startswith("error: --prefix: '_k' is not a MATLAB name")
    assert len(bad.stderr.strip().splitlines()) == 1 and not list(tmp_path.glob("*_simulink.*"))


@pytest.mark.slow
@needs_gcc
def test_cli_writes_the_api_beside_the_header(tmp_path, loop):
    """``mptsc export ... --simulink`` writes the header and the three files beside it; its header
    is the library's (but the provenance line), so the replay above holds for what the CLI writes."""
    _, _, const, tset = loop
    params = tmp_path / "p.toml"
    params.write_text("[params]\n" + "".join(f"{k} = {v!r}\n" for k, v in PARAMS.items()))
    out = tmp_path / "cli" / "new"  # a folder that does not exist yet: made
    done = mptsc("export", params, "--config", REPO / "configs" / "valve_sim.toml", "--simulink",
                 "--prefix", "knee", "--out", out / "knee.h")
    assert done.returncode == 0, done.stderr
    for name in ("knee.h", "knee_simulink.h", "knee_simulink.c", "knee_simulink.m"):
        assert f"wrote {out / name}" in done.stdout
    library = c_header(tset, "knee", {"test": True}, const)
    assert (out / "knee.h").read_text().split("\n")[1:] == library.split("\n")[1:]
    exe = _build(out, "int main(void) { knee_state_t s; if (knee_init(&s)) return 2;\n"
                      '  printf("%a\\n", (double)knee_update(&s, 0.0f, 50.0f)); return s.loop.model != 1; }\n')
    assert subprocess.run([str(exe)], capture_output=True).returncode == 0  # 50 % to go: the large-area model
