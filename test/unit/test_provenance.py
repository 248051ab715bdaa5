"""push_common.provenance: what a result records, the dirty-tree warning on its first line,
relative paths, and the check that names the file, the field and the commit."""
import json
import subprocess

import pytest

from push_common import provenance

pytestmark = pytest.mark.unit


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


@pytest.fixture()
def repo(tmp_path):
    """A small git checkout with a config file, a data folder and one commit."""
    root = tmp_path / "repo"
    (root / "config").mkdir(parents=True)
    (root / "config" / "a.yaml").write_text("x: 1\n")
    (root / "code.py").write_text("print(1)\n")
    _git(root, "init", "-q")
    _git(root, "-c", "user.name=t", "-c", "user.email=t@example.com", "add", ".")
    _git(root, "-c", "user.name=t", "-c", "user.email=t@example.com", "commit", "-qm", "one")
    data = tmp_path / "shared" / "data"
    data.mkdir(parents=True)
    (data / "b.json").write_text("{}")
    return root


def _commit(root):
    return subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()


def test_record_has_every_field_with_relative_paths(repo):
    data = repo.parent / "shared" / "data"
    run = provenance.Run.start(argv=["python", "-m", "x", "--out", str(repo / "results" / "r"),
                                     f"--data={data}"],
                               seeds={"seed": 3}, configs=[repo / "config" / "a.yaml"],
                               data=[data], root=repo)
    rec = run.record()
    assert rec["commit"] == _commit(repo) and rec["dirty"] is False and "warning" not in rec
    assert rec["command"] == "python -m x --out results/r --data=../shared/data"
    assert list(rec["configs"]) == ["config/a.yaml"] and len(rec["configs"]["config/a.yaml"]) == 64
    assert list(rec["data"]) == ["../shared/data"]
    assert rec["seeds"] == {"seed": 3}
    assert rec["machine"]["cores"] >= 1 and rec["machine"]["python"].startswith("3.")
    assert rec["wall_time_s"] >= 0 and rec["started"] <= rec["finished"]
    assert not provenance.absolute_paths(json.dumps(rec))


def test_folder_digest_depends_on_names_and_contents_only(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        (d / "sub").mkdir(parents=True)
        (d / "sub" / "f.txt").write_text("same")
    assert provenance.digest(a) == provenance.digest(b)
    (b / "sub" / "f.txt").write_text("other")
    assert provenance.digest(a) != provenance.digest(b)
    with pytest.raises(FileNotFoundError, match="no file or folder"):
        provenance.digest(tmp_path / "missing")


def test_dirty_tree_is_said_on_the_first_line_of_every_format(repo, tmp_path):
    (repo / "code.py").write_text("print(2)\n")          # an uncommitted change to code
    (repo / "docs" / "results").mkdir(parents=True)
    run = provenance.Run.start(argv=["x"], root=repo)
    rec = run.record()
    assert rec["dirty"] is True and rec["dirty_files"] == ["code.py"]
    j = provenance.write_json(tmp_path / "r.json", {"a": 1, "b": [1, 2]}, rec)
    first = j.read_text().splitlines()[0]
    assert "uncommitted changes" in first
    assert json.loads(j.read_text())["a"] == 1
    md = provenance.write_markdown(tmp_path / "r.md", "| a |\n", rec)
    assert "uncommitted changes" in md.read_text().splitlines()[0]
    c = tmp_path / "r.csv"
    c.write_text(provenance.csv_header(rec) + "a,b\n1,2\n")
    assert "uncommitted changes" in c.read_text().splitlines()[0]
    assert provenance.csv_rows(c) == [{"a": "1", "b": "2"}]
    for f in (j, md, c):
        assert provenance.read_provenance(f)["dirty"] is True


def test_result_folders_do_not_make_the_tree_dirty(repo):
    (repo / "docs" / "results").mkdir(parents=True)
    (repo / "docs" / "results" / "x.json").write_text("{}")
    _git(repo, "add", "docs")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@example.com", "commit", "-qm", "two")
    (repo / "docs" / "results" / "x.json").write_text('{"changed": 1}')   # a rerun writes it
    assert provenance.git_state(repo)["dirty"] is False


def test_check_names_file_field_and_commit(repo, tmp_path):
    good = provenance.Run.start(argv=["x"], root=repo).record()
    out = repo / "docs" / "results"
    out.mkdir(parents=True)
    provenance.write_json(out / "ok.json", {"a": 1}, good)
    assert provenance.check_provenance(out / "ok.json", root=repo) == []
    # no record at all
    (out / "bare.json").write_text('{"a": 1}')
    assert provenance.check_provenance(out / "bare.json", root=repo) == [
        "docs/results/bare.json: no provenance record"]
    # a commit that is not on the branch, a missing field, an absolute path, a dirty tree
    bad = dict(good, commit="0" * 40, dirty=True, dirty_files=["code.py"])
    del bad["seeds"]
    provenance.write_json(out / "bad.json", {"path": "/home/someone/data"}, bad)
    problems = provenance.check_provenance(out / "bad.json", root=repo)
    text = "\n".join(problems)
    assert "docs/results/bad.json: provenance lacks 'seeds'" in text
    assert "written from a dirty tree at 000000000000" in text
    assert "commit 000000000000 is not on this branch" in text
    assert "absolute path(s) ['/home/someone/data" in text
    # a Markdown result edited without its record
    (out / "t.md").write_text("| a |\n")
    assert provenance.check_provenance(out / "t.md", root=repo) == [
        "docs/results/t.md: no provenance record"]


def test_json_text_round_trips_and_keeps_provenance_first():
    rec = {"commit": "abc", "dirty": False}
    text = provenance.json_text({"z": 1, "a": {"b": [1.5]}}, rec)
    assert text.startswith('{"provenance": {"commit": "abc"')
    assert json.loads(text) == {"provenance": rec, "z": 1, "a": {"b": [1.5]}}
    assert json.loads(provenance.json_text({}, rec)) == {"provenance": rec}


def test_paths_outside_the_repository_are_written_without_the_machines_folders(repo, tmp_path):
    out = tmp_path / "run1" / "results"
    assert provenance.relative(out, repo) == "<outside>/results"
    assert provenance.relative(repo / "docs" / "x.md", repo) == "docs/x.md"
    assert provenance.relative(repo.parent / "shared" / "data", repo) == "../shared/data"
    command = provenance.relative_command(["x", "--out", str(out), f"--data={out}"], repo)
    assert command == "x --out '<outside>/results' '--data=<outside>/results'"
    # the check finds such paths whichever way they are written
    assert provenance.absolute_paths("--out ../../tmp/run1 and /tmp/run2") == [
        "/tmp/run2", "../../tmp/run1"]
    assert provenance.absolute_paths("--data ../shared/data/mit_push") == []
