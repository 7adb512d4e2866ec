"""deltaservo.common: number validation messages, sign extension, atomic writes, staged output."""

import os
import re
import signal
import subprocess
import sys

import pytest

from deltaservo.common import (
    StagedOutput,
    check_output_folder,
    require_int,
    require_number,
    sign_extend,
    write_bytes_atomic,
    write_text_atomic,
)


# --- numbers ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: require_int("n_axes", 0, 1, 8), "n_axes must be an integer in 1..8, not 0"),
        (lambda: require_int("n_axes", True, 1, 8), "n_axes must be an integer in 1..8, not True"),
        (lambda: require_int("n_axes", 2.0, 1), "n_axes must be an integer >= 1, not 2.0"),
        (lambda: require_int("--seeds", 21, None, 20), "--seeds must be an integer <= 20, not 21"),
        (lambda: require_int("k", "3"), "k must be an integer, not '3'"),
        (
            lambda: require_number("--duration", 100.0, 0.001, 1),
            "--duration must be a number in [0.001, 1], not 100.0",
        ),
        (lambda: require_number("x", 0, 0, 1, lo_open=True), "x must be a number in (0, 1], not 0"),
        (lambda: require_number("x", 1, 0, 1, hi_open=True), "x must be a number in [0, 1), not 1"),
        (lambda: require_number("x", -1, 0), "x must be a number >= 0, not -1"),
        (lambda: require_number("x", 0, 0, lo_open=True), "x must be a number > 0, not 0"),
        (
            lambda: require_number("drive.gear_ratio", float("inf"), 0, 1000, lo_open=True),
            "drive.gear_ratio must be a finite number in (0, 1000], not inf",
        ),
        (lambda: require_number("x", float("nan")), "x must be a finite number, not nan"),
        (lambda: require_number("x", False, 0, 1), "x must be a number in [0, 1], not False"),
        (
            lambda: require_number("f", 1e9, 50e6 / 2**32, 25e6),
            "f must be a number in [0.0116415, 25000000], not 1000000000.0",
        ),
    ],
)
def test_validation_messages_name_the_value_the_range_and_say_finite_for_inf(call, message):
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        call()
    assert str(info.value) == message


def test_validation_returns_the_value_and_raises_the_callers_error_class():
    class MyError(ValueError):
        pass

    assert require_int("k", 8, 1, 8) == 8
    assert require_number("x", 1, 0, 1) == 1.0 and isinstance(require_number("x", 1, 0, 1), float)
    with pytest.raises(MyError):
        require_int("k", 9, 1, 8, error=MyError)


# --- bits ------------------------------------------------------------------------------------
@pytest.mark.parametrize("width", [1, 2, 16, 18, 32])
def test_sign_extension_matches_twos_complement_bytes(width):
    # oracle: int.from_bytes(signed=True) of the word padded to whole bytes, sign bit replicated
    nbytes = (width + 7) // 8
    for raw in {
        0,
        1,
        (1 << width) - 1,
        1 << (width - 1),
        (1 << (width - 1)) - 1,
        0x5A5A5A5A & ((1 << width) - 1),
    }:
        padded = raw | ((-1 << width) & ((1 << (8 * nbytes)) - 1) if raw >> (width - 1) else 0)
        expected = int.from_bytes(padded.to_bytes(nbytes, "big"), "big", signed=True)
        assert sign_extend(raw, width) == expected
        assert sign_extend(raw | (0b101 << width), width) == expected  # bits above width ignored


# --- atomic writes ---------------------------------------------------------------------------
def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.txt"
    write_text_atomic(path, "one\n")
    write_bytes_atomic(path, b"two\n")
    assert path.read_bytes() == b"two\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_failed_atomic_write_keeps_the_old_file_and_names_the_path_given(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")
    with pytest.raises(TypeError):
        write_bytes_atomic(path, "not bytes")
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    with pytest.raises(OSError, match=re.escape(str(path / "b.txt"))) as info:
        write_text_atomic(path / "b.txt", "x")  # a file as the folder
    assert str(path / "b.txt") in str(info.value) and ".tmp" not in str(info.value)


# --- staged output ---------------------------------------------------------------------------
def _tree(root):
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))
    }


def test_commit_replaces_the_owned_entries_as_a_whole_and_keeps_the_others(tmp_path):
    target = tmp_path / "step"
    (target / "float").mkdir(parents=True)
    (target / "float" / "old.png").write_bytes(b"old plot")
    for name in ("tdc_float.csv", "summary_float.json", "mdds_model.csv", "notes.txt"):
        (target / name).write_text(name)
    with StagedOutput(target, ["*_float.csv", "summary_float.json", "float"]) as stage:
        (stage / "mdds_float.csv").write_text("new")
        (stage / "summary_float.json").write_text("new summary")
        assert _tree(target)["tdc_float.csv"] == b"tdc_float.csv"  # nothing changes before the commit
    assert _tree(target) == {
        "mdds_float.csv": b"new",
        "summary_float.json": b"new summary",
        "mdds_model.csv": b"mdds_model.csv",
        "notes.txt": b"notes.txt",
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step"]  # no staging or trash left


def _stage(target, owns, files, exc=None):
    """Write ``files`` (name: text) through a StagedOutput of ``target``, raising ``exc`` inside."""
    with StagedOutput(target, owns) as stage:
        for name, text in files.items():
            (stage / name).write_text(text)
        if exc is not None:
            raise exc


@pytest.mark.parametrize("exc", [ValueError("bad"), KeyboardInterrupt(), OSError(28, "No space left")])
def test_failure_inside_leaves_the_target_byte_identical_and_says_where(tmp_path, capsys, exc):
    target = tmp_path / "out"
    target.mkdir()
    (target / "a.csv").write_text("previous")
    before = _tree(tmp_path)
    with pytest.raises(type(exc)) as info:
        _stage(target, ["*.csv"], {"a.csv": "half"}, exc)
    assert _tree(tmp_path) == before
    said = str(info.value) if isinstance(exc, ValueError) else capsys.readouterr().err
    assert f"previous results unchanged in {target}" in said


def test_failure_into_a_new_folder_removes_every_folder_it_created(tmp_path):
    with pytest.raises(ValueError, match=r"^bad$"):
        _stage(tmp_path / "a" / "b" / "step", None, {"x.csv": "x"}, ValueError("bad"))
    assert list(tmp_path.iterdir()) == []


def test_staging_left_by_a_killed_process_is_removed_by_the_next_run(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    (tmp_path / f".step.staging-{dead}-abc").mkdir()
    (tmp_path / f".step.replaced-{dead}-abc").mkdir()
    (tmp_path / f".step.staging-{os.getppid()}-abc").mkdir()  # a live process: kept
    with StagedOutput(tmp_path / "step") as stage:
        (stage / "x").write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".step.staging-{os.getppid()}-abc", "step"]


def test_sigint_during_the_commit_waits_until_the_commit_is_complete(tmp_path, monkeypatch):
    from deltaservo.common import staging

    target = tmp_path / "out"
    target.mkdir()
    (target / "a.csv").write_text("old")
    real_rename = os.rename
    calls = []

    def rename_then_interrupt(src, dst):
        real_rename(src, dst)
        calls.append(dst)
        os.kill(os.getpid(), signal.SIGINT)  # arrives in the middle of the renames

    monkeypatch.setattr(staging.os, "rename", rename_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        _stage(target, ["*.csv"], {"a.csv": "new", "b.csv": "new"})
    assert len(calls) == 3  # old a.csv away, new a.csv and b.csv in: all done before the interrupt
    assert _tree(target) == {"a.csv": b"new", "b.csv": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda t: (t / "f").write_text("x") and t / "f", "output folder is a file: "),
        (lambda t: (t / "f").write_text("x") and t / "f" / "sub" / "step", " cannot be created: "),
    ],
)
def test_output_folder_that_cannot_exist_is_refused_naming_it(tmp_path, make, message):
    target = make(tmp_path)
    with pytest.raises(OSError, match=re.escape(message)) as info:
        check_output_folder(target)
    assert message in str(info.value) and str(target) in str(info.value) and "staging" not in str(info.value)


def test_two_commands_committing_into_one_folder_at_once_keep_each_others_results(tmp_path):
    # the float and model backends of one experiment, finishing together (the lock orders commits)
    import threading

    target = tmp_path / "step"
    ready = threading.Barrier(2)
    errors = []

    def backend(name):
        try:
            with StagedOutput(target, [f"*_{name}.csv", f"summary_{name}.json"]) as stage:
                (stage / f"mdds_{name}.csv").write_text(name)
                (stage / f"summary_{name}.json").write_text(name)
                ready.wait(timeout=10)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=backend, args=(b,)) for b in ("float", "model")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=20)
    assert errors == []
    assert _tree(target) == {
        "mdds_float.csv": b"float",
        "summary_float.json": b"float",
        "mdds_model.csv": b"model",
        "summary_model.json": b"model",
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step"]


@pytest.mark.parametrize("existing", [False, True])
def test_ctrl_c_while_the_staging_folder_is_set_up_leaves_nothing_behind(tmp_path, monkeypatch, existing):
    # the interrupt lands after the staging folder exists but before the with-block is entered,
    # where __exit__ would never run
    target = tmp_path / "new" / "out"
    if existing:
        target.mkdir(parents=True)
        (target / "kept.txt").write_text("old")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    real_signal = signal.signal

    def interrupted(sig, handler):
        if sig == signal.SIGTERM and getattr(handler, "__name__", "") == "_sigterm_as_interrupt":
            raise KeyboardInterrupt
        return real_signal(sig, handler)

    monkeypatch.setattr(signal, "signal", interrupted)
    with pytest.raises(KeyboardInterrupt), StagedOutput(target):
        pytest.fail("the block must not run")
    monkeypatch.setattr(signal, "signal", real_signal)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_ctrl_c_just_after_the_rename_stays_a_keyboard_interrupt(tmp_path, monkeypatch):
    import os as _os

    real_replace = _os.replace

    def replace_then_interrupt(src, dst):
        real_replace(src, dst)
        raise KeyboardInterrupt  # the signal handler runs right after the rename

    monkeypatch.setattr(_os, "replace", replace_then_interrupt)
    target = tmp_path / "x.txt"
    with pytest.raises(KeyboardInterrupt):
        write_text_atomic(target, "new")
    monkeypatch.setattr(_os, "replace", real_replace)
    assert target.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["x.txt"]
