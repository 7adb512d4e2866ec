"""``deltaservo hdl prove``: the registry, the refusals, and one property end to end (proved on
the real core, refuted on its mutant with a counterexample VCD). The whole set, with every
mutant, runs in CI as ``deltaservo hdl prove --mutants`` (docs/proofs.md)."""

import pytest

from deltaservo.hdl import prove as hp
from deltaservo.hdl.prove import runner
from deltaservo.hdl.prove.harness import UnknownBug
from deltaservo.sim import cli


def _refused(capsys, argv):
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


def test_every_proof_has_one_claim_and_a_mutant_its_harness_knows():
    assert len(set(hp.proof_names())) == len(hp.PROOFS)
    for proof in hp.PROOFS:
        assert proof.claim.endswith(".") and proof.claim.count(". ") == 0, proof.name
        harness = proof.make(proof.bug)  # a name the harness does not know raises UnknownBug
        assert harness.bug == proof.bug
        harness._MustUse__silence = True


def test_a_harness_refuses_a_bug_it_does_not_know():
    with pytest.raises(UnknownBug, match="no_such_bug"):
        hp.PROOFS[0].make("no_such_bug")


def test_unknown_property_is_one_line_and_writes_nothing(capsys, tmp_path):
    out = tmp_path / "prove"
    err = _refused(capsys, ["hdl", "prove", "--property", "drive_off", "-o", str(out)])
    assert "--property" in err and "'drive_off'" in err
    assert not out.exists()


def test_missing_tool_is_one_line_naming_it(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "TOOLS", (*runner.TOOLS, "no-such-solver-xyz"))
    out = tmp_path / "prove"
    err = _refused(capsys, ["hdl", "prove", "-o", str(out)])
    assert "no-such-solver-xyz not found" in err and "pip install -e .[dev]" in err
    assert not out.exists()


@pytest.mark.slow
def test_estop_proof_holds_on_the_core_and_its_mutant_gives_a_counterexample_vcd(capsys, tmp_path):
    out = tmp_path / "prove"
    rc = cli.main(["hdl", "prove", "--property", "estop_to_safe", "--mutants", "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "| estop_to_safe | smtbmc z3 | 5 | pass |" in text
    assert "| estop_to_safe [bug: three_stage_sync] | smtbmc z3 | 5 | fail |" in text
    vcd = (out / "estop_to_safe__three_stage_sync.vcd").read_text()
    # the trace shows the pin and the core's safe output
    assert "estop_n" in vcd and "safe" in vcd
    table = (out / "proofs.md").read_text()
    assert table.count("\n") == 4  # header, rule, two rows
