"""Co-simulation waves: the time window, the scope and the GTKWave save file (Icarus, VCD).

One closed loop of Experiment 2 (1 ms, one sample) per scope, traced from 0.3 to 0.5 ms into a VCD
read here independently of the code that wrote it (pyvcd for the declarations, a line scan for the
times); the FST the CLI writes comes from the same Verilog (`cosim_waves`) with Icarus's FST writer.
"""

import re

import pytest

from deltaservo.sim.cosim.closed_loop import CosimJobError, run_cosim
from deltaservo.sim.cosim.waves import GTKW_FILE, WavesOptions, parse_scope

FROM_S, TO_S, DURATION_S = 0.3e-3, 0.5e-3, 1e-3


def _read_vcd(path):
    """(full names of the declared variables, times in ps at which any value changed)."""
    from vcd.reader import TokenKind, tokenize

    names, scopes = set(), []
    with open(path, "rb") as f:
        for tok in tokenize(f):
            if tok.kind is TokenKind.SCOPE:
                scopes.append(tok.scope.ident)
            elif tok.kind is TokenKind.UPSCOPE:
                scopes.pop()
            elif tok.kind is TokenKind.VAR:
                names.add(".".join([*scopes, tok.var.reference]))
            elif tok.kind is TokenKind.ENDDEFINITIONS:
                break
    times, t, changed = [], None, False
    with open(path) as f:
        body = f.read().split("$enddefinitions", 1)[1].split("$end", 1)[1]
    for line in body.splitlines():
        if line.startswith("#"):
            if changed:
                times.append(t)
            t, changed = int(line[1:]), False
        elif line and line[0] in "01xzXZb" and t is not None:
            changed = True
    if changed:
        times.append(t)
    return names, times


@pytest.fixture(scope="module")
def traced(tmp_path_factory):
    """scope -> (run folder, VCD names, change times) for ``top`` and ``all``."""
    out = {}
    for scope in ("top", "all"):
        folder = tmp_path_factory.mktemp(f"waves-{scope}")
        run_cosim(
            "trajectory",
            "mdds",
            simulator="icarus",
            duration_s=DURATION_S,
            out_dir=folder,
            waves=WavesOptions(scope, FROM_S, TO_S, file="waves.vcd"),
        )
        out[scope] = (folder, *_read_vcd(folder / "waves.vcd"))
    return out


@pytest.mark.cosim
@pytest.mark.parametrize("scope", ["top", "all"])
def test_window_changes_lie_inside_the_window(traced, scope):
    _, _, times = traced[scope]
    assert times, "no value changes traced"
    assert round(FROM_S * 1e12) == times[0]  # the first dump is the window's opening state
    assert times[-1] <= round(TO_S * 1e12)
    assert times[-1] > round((FROM_S + TO_S) / 2 * 1e12)  # traced on through the window


@pytest.mark.cosim
def test_top_scope_is_smaller_than_all(traced):
    top_folder, top_names, _ = traced["top"]
    all_folder, all_names, _ = traced["all"]
    assert top_names < all_names
    assert all(n.count(".") == 1 for n in top_names)  # cosim_tb's own signals only
    assert any(n.startswith("cosim_tb.dut.quadrature0.") for n in all_names)
    top_bytes = (top_folder / "waves.vcd").stat().st_size
    assert top_bytes < (all_folder / "waves.vcd").stat().st_size / 2


def _gtkw_signals(path):
    names = []
    for raw in path.read_text().splitlines():
        if not raw or raw[0] in "[@-*":
            continue
        line = re.sub(r"^\+\{[^}]*\} ", "", raw)  # an alias
        line = re.sub(r"^\(\d+\)", "", line)  # one bit of an expanded vector: "(15)name"
        names.append(re.sub(r"\[\d+\]$", "", line))  # a bit of a vector: "name[0]"
    return names


@pytest.mark.cosim
@pytest.mark.parametrize("scope", ["top", "all"])
def test_gtkw_names_only_signals_in_the_dump(traced, scope):
    folder, names, _ = traced[scope]
    listed = _gtkw_signals(folder / GTKW_FILE)
    assert listed and set(listed) <= names
    text = (folder / GTKW_FILE).read_text()
    assert '[dumpfile] "waves.vcd"' in text
    for axis in range(3):
        assert f"-axis {axis}" in text
    if scope == "all":  # the core's per-axis story: position, edge age, command, safe
        for sig in ("quadrature2.position", "quadrature2.edge_age_cycles", ".active", "safety.safe"):
            assert any(n.endswith(sig) for n in listed), sig


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scope": "some"}, "waves scope must be one of top, axis, all or a depth >= 1, not 'some'"),
        ({"scope": 0}, "waves scope must be one of"),
        ({"from_s": 2e-3, "to_s": 1e-3}, "waves from_s (0.002) must be before to_s (0.001)"),
        ({"file": "w.txt"}, "waves file must be a name ending in .fst or .vcd"),
    ],
)
def test_bad_waves_options_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        WavesOptions(**kwargs)


def test_window_after_the_run_is_refused_before_any_build(tmp_path):
    with pytest.raises(ValueError, match=re.escape("to_s 0.003 lies after the end of the run (0.002)")):
        run_cosim("trajectory", "mdds", duration_s=2e-3, out_dir=tmp_path, waves=WavesOptions("top", 0, 3e-3))
    with pytest.raises(CosimJobError, match="simulator='icarus'"):
        run_cosim(
            "trajectory", "mdds", simulator="verilator", duration_s=2e-3, waves=WavesOptions(file="w.vcd")
        )
    assert not any(tmp_path.iterdir())


def test_depth_scope_accepts_its_decimal_text():
    assert parse_scope("2") == 2 and parse_scope("axis") == "axis"


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--waves-scope", "deep"], ["--waves-scope", "'deep'"]),
        (["--waves-from-ms", "-1"], ["--waves-from-ms", "-1"]),
        (["--waves-from-ms", "2"], ["--waves-from-ms", "2"]),  # the run is 2 ms
        (["--waves-to-ms", "2.5"], ["--waves-to-ms", "2.5"]),
        (["--waves-from-ms", "1", "--waves-to-ms", "0.5"], ["--waves-to-ms", "0.5"]),
    ],
)
def test_cli_refuses_a_bad_waves_option_in_one_line_naming_it(argv, names, tmp_path, monkeypatch, capsys):
    from deltaservo.sim import cli

    monkeypatch.chdir(tmp_path)
    try:
        status = cli.main(["cosim", "trajectory", "--sim", "icarus", "--duration", "0.002", *argv])
    except SystemExit as exc:  # argparse refuses by exiting
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, err
    assert all(n in err for n in names), err
    assert not any(tmp_path.iterdir())  # nothing written
