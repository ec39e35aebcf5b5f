"""Output files (twinguard.verifier.core.files): never through a symbolic link, written atomically, and never
over a folder or a generated file twinguard did not write."""

import json
import os
import stat
from pathlib import Path

import pytest

from tests.support import write_scenario
from twinguard.generator import load_scenario, render_model, render_properties, write_model
from twinguard.verifier.core import files
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import MARKER, open_append, prepare_run_folder, read_marker, write_bytes, write_text
from twinguard.verifier.core.runs import version


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture
def outside(tmp_path):
    """A file outside the output folder that a planted link points to."""
    d = tmp_path / "outside"
    d.mkdir()
    victim = d / "precious.txt"
    victim.write_text("keep me\n")
    return victim


# --------------------------------------------------------------------------------------------
# symbolic links


@pytest.mark.parametrize("writer", [lambda p: write_text(p, "new\n"), lambda p: write_bytes(p, b"new\n")])
def test_a_symlink_as_target_is_refused_and_its_target_untouched(tmp_path, outside, writer):
    out = tmp_path / "run"
    out.mkdir()
    link = out / "report.json"
    link.symlink_to(outside)
    with pytest.raises(UsageError, match=r"report\.json.*symbolic link"):
        writer(link)
    assert outside.read_text() == "keep me\n"
    assert link.is_symlink() and _temps(out) == []


def test_a_dangling_symlink_as_target_is_refused_and_nothing_is_created(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "report.md").symlink_to(tmp_path / "created-through-the-link")
    with pytest.raises(UsageError, match="symbolic link"):
        write_text(out / "report.md", "x")
    assert not (tmp_path / "created-through-the-link").exists()


def test_a_symlinked_parent_folder_is_refused(tmp_path, outside):
    out = tmp_path / "run"
    out.mkdir()
    (out / "figures").symlink_to(outside.parent, target_is_directory=True)
    for target in (out / "figures" / "precious.txt", out / "figures" / "new" / "deeper.svg"):
        with pytest.raises(UsageError, match=r"figures is a symbolic link") as e:
            write_text(target, "overwritten\n")
        assert str(target) in str(e.value)
    assert outside.read_text() == "keep me\n"
    assert sorted(p.name for p in outside.parent.iterdir()) == ["precious.txt"]


def test_a_relative_path_through_a_symlink_is_refused(tmp_path, outside, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("linked").symlink_to(outside.parent, target_is_directory=True)
    with pytest.raises(UsageError, match="linked is a symbolic link"):
        write_text(Path("linked") / "precious.txt", "overwritten\n")
    assert outside.read_text() == "keep me\n"


def test_a_link_only_root_could_make_is_followed_by_other_users(tmp_path, monkeypatch):
    # /tmp on macOS, /home on Fedora Silverblue: owned by root, in a folder only root may write
    real = tmp_path / "real"
    real.mkdir()
    sys_dir = tmp_path / "sys"
    sys_dir.mkdir(mode=0o755)
    (sys_dir / "tmp").symlink_to(real, target_is_directory=True)
    link_st, dir_st = os.lstat(sys_dir / "tmp"), os.lstat(sys_dir)
    if link_st.st_uid != 0 or dir_st.st_uid != 0 or dir_st.st_mode & 0o022:
        pytest.skip("needs root to make a root-owned link")
    with pytest.raises(UsageError):  # as root itself: no link is followed
        write_text(sys_dir / "tmp" / "a.txt", "x")
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    write_text(sys_dir / "tmp" / "a.txt", "x")
    assert (real / "a.txt").read_text() == "x"
    with pytest.raises(UsageError):  # the target itself is never followed
        write_text(sys_dir / "tmp", "x")


# --------------------------------------------------------------------------------------------
# atomic writes


def test_a_large_file_is_replaced_atomically_and_no_temporary_file_remains(tmp_path):
    path = tmp_path / "run" / "scheduler.json"
    old = "[" + ",".join(["1"] * 2_000_000) + "]\n"
    write_text(path, old)
    assert path.read_text() == old
    reader = open(path, encoding="utf-8")  # a reader that opened the old file ...
    inode = path.stat().st_ino
    new = "[" + ",".join(["2"] * 3_000_000) + "]\n"
    write_text(path, new)
    assert path.read_text() == new
    assert reader.read() == old  # ... reads all of it, not half of the new one
    reader.close()
    assert path.stat().st_ino != inode  # a new file renamed over the old, not rewritten
    assert _temps(path.parent) == [] and sorted(p.name for p in path.parent.iterdir()) == ["scheduler.json"]


def test_a_failed_write_leaves_the_old_file_and_no_partial_one(tmp_path, monkeypatch):
    path = tmp_path / "report.json"
    write_text(path, "old\n")

    def crash(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(UsageError, match=r"cannot write .*report\.json: No space left"):
        write_text(path, "new but never complete\n")
    monkeypatch.undo()
    assert path.read_text() == "old\n"
    assert _temps(tmp_path) == []


def test_writes_create_folders_keep_bytes_and_refuse_folders(tmp_path):
    path = write_text(tmp_path / "a" / "b" / "report.md", "line\r\nnext\n")
    assert path == tmp_path / "a" / "b" / "report.md"
    assert path.read_bytes() == b"line\r\nnext\n"  # no newline translation
    assert write_bytes(tmp_path / "x.bin", b"\x00\xff").read_bytes() == b"\x00\xff"
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()
    path.chmod(0o600)
    write_text(path, "private\n")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600  # replacing keeps the file's permissions
    with pytest.raises(UsageError, match="it is a folder"):
        write_text(tmp_path / "a", "x")
    (tmp_path / "file").write_text("")
    with pytest.raises(UsageError, match="not a folder"):
        write_text(tmp_path / "file" / "inside.txt", "x")


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


# --------------------------------------------------------------------------------------------
# the append-only log


def test_open_append_appends_and_creates(tmp_path):
    path = tmp_path / "run" / "mission.jsonl"
    with open_append(path) as f:
        f.write("one\n")
    with open_append(path) as f:
        f.write("two\n")
    assert path.read_text() == "one\ntwo\n"


def test_open_append_refuses_a_symlink_and_leaves_its_target(tmp_path, outside):
    link = tmp_path / "mission.jsonl"
    link.symlink_to(outside)
    with pytest.raises(UsageError, match="symbolic link"):
        open_append(link)
    assert outside.read_text() == "keep me\n"


def test_open_append_refuses_a_link_planted_after_the_check(tmp_path, outside, monkeypatch):
    # O_NOFOLLOW itself refuses the link, not only the check before it
    link = tmp_path / "mission.jsonl"
    link.symlink_to(outside)
    monkeypatch.setattr(files, "check_no_symlink", lambda p, **kw: Path(p))
    monkeypatch.setattr(files.os, "lstat", lambda p, _l=os.lstat: _l(outside) if Path(p) == link else _l(p))
    with pytest.raises(UsageError, match="symbolic link"):
        open_append(link)
    monkeypatch.undo()
    assert outside.read_text() == "keep me\n"


def test_open_append_refuses_a_symlinked_folder_and_a_fifo(tmp_path, outside):
    (tmp_path / "logs").symlink_to(outside.parent, target_is_directory=True)
    with pytest.raises(UsageError, match="logs is a symbolic link"):
        open_append(tmp_path / "logs" / "precious.txt")
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(UsageError, match="not a regular file"):
        open_append(tmp_path / "fifo")


def test_mission_log_refuses_a_symlinked_log(tmp_path, outside):
    from twinguard.verifier.monitor.log_writer import MissionLog

    link = tmp_path / "mission.jsonl"
    link.symlink_to(outside)
    with pytest.raises(UsageError, match="symbolic link"):
        MissionLog(link)
    assert outside.read_text() == "keep me\n"
    log = MissionLog(tmp_path / "real.jsonl")
    log.write({"kind": "header", "x": float("inf")})
    log.close()
    rec = json.loads((tmp_path / "real.jsonl").read_text())
    assert {k: v for k, v in rec.items() if k not in ("prev", "hash")} == {"kind": "header", "x": "inf"}


# --------------------------------------------------------------------------------------------
# run folders


def test_run_folder_creates_and_marks_a_missing_folder(tmp_path):
    d = prepare_run_folder(tmp_path / "reports" / "out" / "run", "verify")
    assert d.is_dir() and sorted(p.name for p in d.iterdir()) == [MARKER]
    assert json.loads((d / MARKER).read_text()) == {"kind": "verify", "version": version()}
    assert read_marker(d) == {"kind": "verify", "version": version()}


def test_run_folder_accepts_an_empty_folder_and_marks_it(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    assert prepare_run_folder(d, "monitor") == d
    assert read_marker(d)["kind"] == "monitor"


def test_run_folder_refuses_a_foreign_non_empty_folder(tmp_path):
    d = tmp_path / "home"
    d.mkdir()
    (d / "thesis.tex").write_text("years of work")
    with pytest.raises(UsageError) as e:
        prepare_run_folder(d, "verify")
    assert str(e.value) == (
        f"{d} is not empty and was not written by `twinguard verify` "
        "(choose an empty folder, or pass --force to write into it anyway)"
    )
    assert sorted(p.name for p in d.iterdir()) == ["thesis.tex"]


def test_run_folder_accepts_its_own_kind_again_and_refuses_another(tmp_path):
    d = prepare_run_folder(tmp_path / "run", "verify")
    (d / "report.json").write_text("{}")
    assert prepare_run_folder(d, "verify") == d
    with pytest.raises(UsageError, match=r"not written by `twinguard campaign` \(it holds a `twinguard verify` run\)"):
        prepare_run_folder(d, "campaign")


def test_run_folder_with_force_writes_into_a_foreign_folder_without_claiming_it(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("x")
    assert prepare_run_folder(d, "verify", force=True) == d
    assert read_marker(d) is None  # still not twinguard's: the next run needs --force too
    with pytest.raises(UsageError):
        prepare_run_folder(d, "verify")


def test_a_prediction_may_join_a_mission_folder(tmp_path):
    mission = prepare_run_folder(tmp_path / "mission", "monitor")
    (mission / "mission.jsonl").write_text("")
    assert prepare_run_folder(mission, ("predict", "monitor")) == mission
    assert read_marker(mission)["kind"] == "monitor"  # still the mission's folder
    fresh = prepare_run_folder(tmp_path / "fresh", ("predict", "monitor"))
    assert read_marker(fresh)["kind"] == "predict"
    v = prepare_run_folder(tmp_path / "v", "verify")
    (v / "report.json").write_text("{}")
    with pytest.raises(UsageError, match="`twinguard predict`"):
        prepare_run_folder(v, ("predict", "monitor"))


def test_run_folder_recognises_runs_written_before_the_marker(tmp_path):
    v = tmp_path / "old-verify"
    v.mkdir()
    (v / "report.json").write_text(json.dumps({"schema": "twinguard.safety-report/1"}))
    assert prepare_run_folder(v, "verify") == v and read_marker(v)["kind"] == "verify"
    m = tmp_path / "old-mission"
    m.mkdir()
    (m / "log.jsonl").write_text(json.dumps({"kind": "header", "schema": "twinguard.mission-log/1"}) + "\n")
    assert prepare_run_folder(m, "monitor") == m and read_marker(m)["kind"] == "monitor"
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "report.json").write_text(json.dumps({"schema": "somebody-else/1"}))
    with pytest.raises(UsageError):
        prepare_run_folder(fake, "verify")


def test_run_folder_refuses_links_files_and_forged_markers(tmp_path, outside):
    link = tmp_path / "out"
    link.symlink_to(outside.parent, target_is_directory=True)
    with pytest.raises(UsageError, match="symbolic link"):
        prepare_run_folder(link, "verify", force=True)
    with pytest.raises(UsageError, match="symbolic link"):
        prepare_run_folder(link / "run", "verify")
    assert sorted(p.name for p in outside.parent.iterdir()) == ["precious.txt"]
    (tmp_path / "a-file").write_text("")
    with pytest.raises(UsageError, match="not a folder"):
        prepare_run_folder(tmp_path / "a-file", "verify", force=True)
    d = tmp_path / "linked-marker"
    d.mkdir()
    (d / "data.csv").write_text("1,2")
    (tmp_path / "elsewhere.json").write_text(json.dumps({"kind": "verify"}))
    (d / MARKER).symlink_to(tmp_path / "elsewhere.json")
    with pytest.raises(UsageError):  # a marker that is a link is no marker
        prepare_run_folder(d, "verify")
    with pytest.raises(ValueError):
        prepare_run_folder(tmp_path / "k", ())


# --------------------------------------------------------------------------------------------
# generated files: generate -o . replaces only what twinguard generated


@pytest.fixture
def tiny(tmp_path):
    folder = tmp_path / "scenario"
    folder.mkdir()
    return load_scenario(str(write_scenario(folder)))


def test_generated_files_start_with_the_twinguard_line(tiny):
    assert render_model(tiny).startswith("// twinguard:")
    assert render_properties(tiny).splitlines()[0] == '// twinguard: properties of scenario "tiny"'


def test_write_model_refuses_to_overwrite_a_foreign_prism_file(tmp_path, tiny):
    out = tmp_path / "cwd"
    out.mkdir()
    mine = out / "tiny.prism"
    mine.write_text("mdp\nmodule hand_written endmodule\n")
    with pytest.raises(UsageError, match=r"tiny\.prism exists and was not written by twinguard"):
        write_model(tiny, out)
    assert mine.read_text() == "mdp\nmodule hand_written endmodule\n"
    assert not (out / "tiny.props").exists()  # nothing written when one file is refused
    (out / "tiny.props").write_text("P>=0.5 [ F x=1 ]\n")
    mine.unlink()
    with pytest.raises(UsageError, match=r"tiny\.props exists"):
        write_model(tiny, out)
    assert not mine.exists()
    prism, props = write_model(tiny, out, force=True)
    assert prism.read_text() == render_model(tiny) and props.read_text() == render_properties(tiny)


def test_write_model_overwrites_its_own_files(tmp_path, tiny):
    out = tmp_path / "cwd"
    out.mkdir()
    (out / "unrelated.txt").write_text("not touched")
    prism, props = write_model(tiny, out)
    prism.write_text(prism.read_text() + "// an old rendering\n")
    props.write_text("// best achievable safety: reach the goal without crashing\n")  # before the marker line
    assert write_model(tiny, out) == (prism, props)
    assert prism.read_text() == render_model(tiny) and props.read_text() == render_properties(tiny)
    assert (out / "unrelated.txt").read_text() == "not touched"
    assert _temps(out) == []


def test_write_model_never_writes_through_a_symlink_even_with_force(tmp_path, tiny, outside):
    out = tmp_path / "cwd"
    out.mkdir()
    (out / "tiny.props").symlink_to(outside)
    for force in (False, True):
        with pytest.raises(UsageError, match="symbolic link"):
            write_model(tiny, out, force=force)
    assert outside.read_text() == "keep me\n" and not (out / "tiny.prism").exists()
