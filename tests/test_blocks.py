"""Declared blocks (dualtele/blocks.py) and the laws built on them (the schemes' laws).

1. A block's offsets are contiguous and follow its declaration; an extension keeps them;
   packing by name refuses unknown, missing and wrongly sized fields.
2. Every law's node packs exactly its declared parameters, and its index table addresses the
   signals of its scheme's layout.
3. `law_tick` runs, for each law id, exactly that law's kernel: from the same state and
   vector, the dispatch and the kernel leave the same bits.
4. An integer block (a node's counters, a channel's line) gives rows of any dtype, and a
   kernel compiled against its offsets reads and writes the fields it names.
5. No module keeps a positional list by hand (`(A, B, ...) = range(n)`), and no module-level
   constant name has two meanings (values) in two modules.
"""

from __future__ import annotations

import ast
import operator
from pathlib import Path

import numpy as np
import pytest

from dualtele.blocks import Block, Entry, Field, IndexTable, codes
from dualtele.jit import kernel
from dualtele.schemes import registry
from dualtele.topology import NODES


def test_offsets_follow_the_declaration_and_extensions_keep_them():
    b = Block("test params", (Field("Ts", 1, "s"), Field("A", 16), Field("M", 1, "kg")))
    assert (b.at.Ts, b.at.A, b.at.M, b.size) == (0, 1, 17, 18)
    e = b.extend("test law params", (Field("b", 2, "N s/m"),))
    assert (e.at.Ts, e.at.A, e.at.M, e.at.b, e.size) == (0, 1, 17, 18, 20)
    assert e.slice("b") == slice(18, 20) and e.describe()[-1] == ("b", 18, 2, "N s/m")
    r = e.record(np.arange(20.0))
    assert (r.Ts, r.M, r.b) == (0.0, 17.0, (18.0, 19.0)) and len(r.A) == 16


def test_pack_sets_fields_by_name_and_refuses_what_is_not_declared():
    b = Block("test params", (Field("Ts", 1, "s"), Field("K", 4)))
    v = b.pack(Ts=0.01, K=np.arange(4.0).reshape(2, 2))
    assert v.tolist() == [0.01, 0.0, 1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match=r"missing fields \['K'\]"):
        b.pack(Ts=0.01)
    with pytest.raises(ValueError, match=r"unknown fields \['Tz'\]"):
        b.pack(Ts=0.01, K=np.zeros(4), Tz=1.0)
    with pytest.raises(ValueError, match="'K' takes 4 values, got 3"):
        b.pack(Ts=0.01, K=np.zeros(3))
    with pytest.raises(ValueError, match="declared twice"):
        Block("bad", (Field("a"), Field("a")))


def test_zeros_of_any_dtype_and_rows_and_codes_by_name():
    b = Block("test ints", (Field("head"), Field("count"), Field("slots", 3)))
    v = b.zeros()
    assert v.shape == (5,) and v.dtype == np.float64 and not v.any()
    t = b.zeros(2, 4, dtype=np.int64)
    assert t.shape == (2, 4, 5) and t.dtype == np.int64 and not t.any()
    c = codes("test codes", ("span", "grow", "stop"))
    assert (c.span, c.grow, c.stop) == (0, 1, 2) and tuple(c) == (0, 1, 2)
    with pytest.raises(ValueError, match="declared twice"):
        codes("bad codes", ("a", "a"))
    with pytest.raises(ValueError, match="identifiers"):
        codes("bad codes", ("for",))


_TI = Block("test line", (Field("head"), Field("count"), Field("slots", 3)))
_TA = _TI.at


@kernel
def _line_push(ci, q, v):
    """A kernel that knows the block by its offsets alone: push v on row q's slots."""
    n = ci[q, _TA.count]
    ci[q, _TA.slots + n] = v
    ci[q, _TA.count] = n + 1
    return ci[q, _TA.head] + n


def test_a_kernel_addresses_an_int64_table_by_field_name():
    ci = _TI.zeros(2, dtype=np.int64)
    ci[1, _TA.head] = 10
    assert [_line_push(ci, 1, 7), _line_push(ci, 1, 8), _line_push(ci, 0, 9)] == [10, 11, 0]
    assert ci.tolist() == [[0, 1, 9, 0, 0], [10, 2, 7, 8, 0]]


def test_an_index_table_names_the_missing_signal():
    from dualtele.topology import layout
    t = IndexTable("test index", (Entry("x", "x_meas"), Entry("o", "rx_{other}_x_meas"), Entry("w", "nope")))
    with pytest.raises(ValueError, match="m1 has no signal 'nope'"):
        t.build(layout("m1"), "m1")
    ok = IndexTable("test index", t.entries[:2]).build(layout("m1"), "m1")
    assert ok.tolist() == [layout("m1").start("x_meas"), layout("m1").start("rx_m2_x_meas")]


@pytest.fixture(scope="module")
def built():
    """Every scheme's nodes, built from experiment 1 (paper) and 2 (the baselines' config)."""
    from pathlib import Path

    from dualtele.config import load_config
    from dualtele.runtime.lockstep import build_nodes
    root = Path(__file__).resolve().parents[1]
    out = {}
    for sc in registry.builtin_names():
        cfg = load_config(root / "configs/paper/exp1.yaml", [f"scheme={sc}", "timing.duration=1"])
        out[sc] = build_nodes(cfg)[1]
    return out


def test_every_node_packs_its_laws_declared_blocks(built):
    seen = set()
    for sc, nodes in built.items():
        for n in NODES:
            node = nodes[n]
            law = registry.get(sc).law("slave" if n == "slave" else "master")
            assert node.law is law
            assert node.P.shape == (law.params.size,) and node.S.shape == (law.state.size,)
            assert node.ix.shape == (law.index.size,) and node.ix.max() < len(node.layout)
            assert node.cmd == node.layout["F_cmd" if n != "slave" else "tau"]
            assert node.python_steps == ()              # closed-form terms, steady observer: all compiled
            seen.add(node.law.name)
    assert seen == {registry.get(sc).law(r).name for sc in built for r in ("master", "slave")}
    assert len(seen) == 2 * len(built)                  # no law serves two schemes


def _rng_row(node, seed):
    rng = np.random.default_rng(seed)
    row = rng.uniform(-1.0, 1.0, len(node.layout))
    obs, tr = node.device.observe().copy(), node.device.truth().copy()
    return row, obs + rng.uniform(-0.01, 0.01, obs.shape), tr


@pytest.mark.timeout(600)
@pytest.mark.parametrize("safe", [False, True])
def test_law_tick_runs_the_law_of_the_nodes_role(built, safe):
    """The node step's law dispatch, bound to a scheme's laws, runs the role's law exactly as
    calling that law's kernel does."""
    from dualtele.runtime.step import MASTER_ROLE, SLAVE_ROLE, for_scheme, law_tick
    for sc, nodes in built.items():
        tick = for_scheme(law_tick, sc)
        for i, n in enumerate(NODES):
            node = nodes[n]
            row, obs, tr = _rng_row(node, 10 * i + len(sc))
            g = 0.4 if safe else 1.0
            a_row, a_S, a_T = row.copy(), node.S.copy(), node.T.copy()
            b_row, b_S, b_T = row.copy(), node.S.copy(), node.T.copy()
            extra = (True,) if n == "slave" else ()
            node.kernel(node.P, a_S, node.coef, a_T, node.ix, obs, tr, a_row, 0.5, g, safe, *extra)
            tick(SLAVE_ROLE if n == "slave" else MASTER_ROLE, node.P, b_S, node.coef, b_T, node.ix, obs, tr, b_row, 0.5, g, safe, True)
            assert np.array_equal(a_row, b_row) and np.array_equal(a_S, b_S), (sc, n)
            assert not np.array_equal(a_row, row), (sc, n)       # the tick wrote something


# ------------------------------------------------------------------ 5. no hand-kept lists, one meaning per name
SRC = Path(__file__).resolve().parents[1] / "src" / "dualtele"
# names a module defines in each of several modules on purpose, each with its own value
SHARED = {
    "MASTER", "SLAVE",      # each law module's pair of laws (nodes/*.py), named by its scheme's declaration
    "SCHEME",               # each scheme module's declaration (dualtele/schemes/*.py), found by the registry
}
_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.FloorDiv: operator.floordiv,
        ast.Pow: operator.pow, ast.LShift: operator.lshift, ast.RShift: operator.rshift, ast.BitOr: operator.or_,
        ast.BitAnd: operator.and_, ast.Mod: operator.mod}


def _int(node, env):
    """The int a constant expression of ints and earlier int constants has, else None."""
    if isinstance(node, ast.Constant):
        return node.value if type(node.value) is int else None
    if isinstance(node, ast.Name):
        return env.get(node.id)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Invert)):
        v = _int(node.operand, env)
        return None if v is None else -v if isinstance(node.op, ast.USub) else ~v
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        a, b = _int(node.left, env), _int(node.right, env)
        return None if a is None or b is None else _OPS[type(node.op)](a, b)
    return None


def scan(root: Path):
    """(range lists, {name: {module: int value}}, {name: {module: source of the value}}) of the
    module-level ALL_CAPS constants under root."""
    ranges, ints, texts = [], {}, {}
    for f in sorted(root.rglob("*.py")):
        mod, env = str(f.relative_to(root)), {}
        for st in ast.parse(f.read_text()).body:
            if not isinstance(st, ast.Assign):
                continue
            v = st.value
            for t in st.targets:
                if (isinstance(t, (ast.Tuple, ast.List)) and isinstance(v, ast.Call)
                        and isinstance(v.func, ast.Name) and v.func.id == "range"):
                    ranges.append(f"{mod}:{st.lineno}")
                if isinstance(t, ast.Name):
                    pairs = [(t.id, v)]
                elif isinstance(t, ast.Tuple) and isinstance(v, ast.Tuple) and len(t.elts) == len(v.elts):
                    pairs = [(e.id, x) for e, x in zip(t.elts, v.elts) if isinstance(e, ast.Name)]
                else:
                    pairs = []
                for name, x in pairs:
                    if not name.isupper():
                        continue
                    texts.setdefault(name, {})[mod] = ast.unparse(x)
                    n = _int(x, env)
                    if n is not None:
                        env[name] = n
                        ints.setdefault(name, {})[mod] = n
    return ranges, ints, texts


def _twice(defs):
    return {k: d for k, d in defs.items() if len(d) > 1 and len(set(d.values())) > 1 and k not in SHARED}


def test_the_scan_finds_range_lists_and_names_of_two_meanings(tmp_path):
    (tmp_path / "a.py").write_text("X_A, X_B = range(2)\nN_X = 2\nK = 1 << 4\nNAMES = ('a',)\n")
    (tmp_path / "b.py").write_text("N_X = 3\nK = 16\nNAMES = ('b',)\nlow = 1\n")
    ranges, ints, texts = scan(tmp_path)
    assert ranges == ["a.py:1"]
    assert _twice(ints) == {"N_X": {"a.py": 2, "b.py": 3}}
    assert set(_twice(texts)) == {"N_X", "K", "NAMES"} and "low" not in texts


def test_no_module_keeps_a_positional_list_by_hand():
    ranges, _, _ = scan(SRC)
    assert not ranges, f"(A, B, ...) = range(n): declare a Block (blocks.py) or codes() instead: {ranges}"


def test_no_integer_constant_means_two_things_in_two_modules():
    _, ints, _ = scan(SRC)
    assert not _twice(ints), _twice(ints)


def test_no_constant_name_means_two_things_in_two_modules():
    _, _, texts = scan(SRC)
    assert not _twice(texts), f"rename one, or import the one declaration: {_twice(texts)}"
