"""code_version names the package version and, in a git checkout, the commit and whether it was modified."""
from __future__ import annotations

import subprocess

import scorelm
from scorelm import provenance


def test_code_version_names_this_checkouts_commit_or_says_unknown():
    provenance.code_version.cache_clear()
    got = provenance.code_version()
    assert got["version"] == scorelm.__version__
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=provenance.Path(provenance.__file__).parent,
                          capture_output=True, text=True)
    if head.returncode == 0:
        assert got["commit"] == head.stdout.strip() and len(got["commit"]) == 40
        assert isinstance(got["modified"], bool)
    else:
        assert got == {"version": scorelm.__version__, "commit": "unknown", "modified": None}


def test_without_git_the_commit_is_unknown(monkeypatch):
    provenance.code_version.cache_clear()
    monkeypatch.setattr(provenance, "_git", lambda args, cwd: None)
    try:
        assert provenance.code_version() == {"version": scorelm.__version__, "commit": "unknown", "modified": None}
    finally:
        provenance.code_version.cache_clear()


def test_a_git_failure_is_not_an_error(monkeypatch, tmp_path):
    def boom(*a, **k):
        raise OSError("no git here")
    monkeypatch.setattr(provenance.subprocess, "run", boom)
    assert provenance._git(["rev-parse", "HEAD"], tmp_path) is None
