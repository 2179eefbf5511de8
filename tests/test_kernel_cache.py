"""numba's kernel cache follows every source a kernel was compiled from (torobo_sim/kernel_cache.py)."""

import os
import subprocess
import sys
from pathlib import Path

from torobo_sim import kernel_cache
from torobo_sim.paths import ROOT

KERNEL = '''from numba import njit

from kc_pkg import consts
{guard_import}

@njit(cache=True)
def f():
    return consts.C

{guard}
'''


def _package(tmp_path: Path, guarded: bool) -> Path:
    pkg = tmp_path / "kc_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "consts.py").write_text("C = 1\n")
    (pkg / "kern.py").write_text(KERNEL.format(
        guard_import="from torobo_sim import kernel_cache" if guarded else "",
        guard='kernel_cache.guard(globals(), package="kc_pkg")' if guarded else ""))
    return pkg


def _call(tmp_path: Path) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", "from kc_pkg import kern; print(kern.f())"], env=env,
                         capture_output=True, text=True, check=True)
    return out.stdout.strip()


def _edit_constant(pkg: Path) -> None:
    f = pkg / "consts.py"
    f.write_text("C = 2\n")  # the same size: only the bytes and the time differ
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))


def test_numba_alone_keeps_a_stale_kernel(tmp_path):
    """The limitation the guard exists for: an edit to an imported module leaves the old code."""
    pkg = _package(tmp_path, guarded=False)
    assert _call(tmp_path) == "1"
    _edit_constant(pkg)
    assert _call(tmp_path) == "1"  # numba's cache answered for the old constant


def test_the_guard_recompiles_after_an_imported_module_changed(tmp_path, monkeypatch):
    pkg = _package(tmp_path, guarded=True)
    assert _call(tmp_path) == "1"
    assert _call(tmp_path) == "1"  # cached, same sources
    _edit_constant(pkg)
    assert _call(tmp_path) == "2"
    monkeypatch.syspath_prepend(str(tmp_path))  # so that this process finds kc_pkg's modules too
    stamps = list((pkg / "__pycache__").glob("kern" + kernel_cache.STAMP_SUFFIX))
    assert len(stamps) == 1 and stamps[0].read_text() == kernel_cache.sources_digest(str(pkg / "kern.py"), "kc_pkg")


def test_the_sources_are_followed_through_imports():
    names = lambda f: {p.relative_to(ROOT / "torobo_sim").as_posix() for p in kernel_cache.project_sources(f)}  # noqa: E731
    fast = names(str(ROOT / "torobo_sim" / "pvrnn" / "fast.py"))
    assert {"pvrnn/fast.py", "pvrnn/simd.py", "pvrnn/libm_exp.py"} <= fast and "robot/model.py" not in fast
    bptt = names(str(ROOT / "torobo_sim" / "pvrnn" / "fast_bptt.py"))
    assert {"pvrnn/fast.py", "pvrnn/simd.py"} <= bptt  # through fast.py
    sim = names(str(ROOT / "torobo_sim" / "env" / "sim.py"))
    assert {"robot/controller.py", "robot/model.py", "human/scripted.py"} <= sim


def test_relative_and_function_local_imports_are_followed_without_importing(tmp_path, monkeypatch):
    pkg = tmp_path / "kc_rel"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("raise RuntimeError('imported')\n")
    (pkg / "sub" / "a.py").write_text("from . import b\nfrom ..c import X\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    import kc_rel.d\n")
    (pkg / "c.py").write_text("X = 1\n")
    (pkg / "d.py").write_text("raise RuntimeError('imported')\n")
    (pkg / "unused.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    got = {p.relative_to(pkg).as_posix() for p in kernel_cache.project_sources(str(pkg / "sub" / "a.py"), "kc_rel")}
    assert got == {"__init__.py", "sub/__init__.py", "sub/a.py", "sub/b.py", "c.py", "d.py"}


def test_every_module_with_cached_kernels_is_guarded():
    for f in sorted((ROOT / "torobo_sim").rglob("*.py")):
        text = f.read_text()
        cached = "= dict(cache=True" in text or any(
            line.lstrip().startswith("@") and "cache=True" in line for line in text.splitlines())
        if cached:
            assert "\nkernel_cache.guard(globals())" in text, f


# ------------------------------------------------ a cache another user could write is not read


def _stat_as(real_stat, name: str, **fields):
    """``os.stat`` with ``fields`` of the stat result replaced for the file called ``name``."""
    def fake(path, *a, **k):
        st = real_stat(path, *a, **k)
        if os.path.basename(os.fspath(path)) != name:
            return st
        values = list(st[:10])
        for key, v in fields.items():
            values[("st_mode", "st_ino", "st_dev", "st_nlink", "st_uid", "st_gid").index(key)] = v
        return os.stat_result(values)
    return fake


def test_distrust_names_a_cache_file_another_user_could_have_placed(tmp_path, monkeypatch):
    uid = os.getuid()
    folder = tmp_path / "__pycache__"
    assert kernel_cache.distrust(folder) is None  # not made yet: numba makes it, as this user
    folder.mkdir(mode=0o755)
    folder.chmod(0o755)
    (folder / "fast.f-1.py311.nbi").write_bytes(b"")
    (folder / "fast.f-1.py311.nbi").chmod(0o644)
    (folder / "notes.txt").write_text("")
    (folder / "notes.txt").chmod(0o666)  # not a cache file: never read by numba
    assert kernel_cache.distrust(folder) is None
    (folder / "fast.f-1.py311.nbi").chmod(0o646)
    assert kernel_cache.distrust(folder) == "fast.f-1.py311.nbi is writable by every user"
    (folder / "fast.f-1.py311.nbi").chmod(0o644)
    folder.chmod(0o757)
    assert kernel_cache.distrust(folder) == "the folder is writable by every user"
    folder.chmod(0o755)
    real = os.stat
    other = 4242 if uid != 4242 else 4243
    monkeypatch.setattr(os, "stat", _stat_as(real, "fast.f-1.py311.nbi", st_uid=other))
    assert kernel_cache.distrust(folder) == f"fast.f-1.py311.nbi belongs to another user (uid {other})"
    # group-writable: only for a user-private group; gid 0 is no unknown user's own
    monkeypatch.setattr(os, "stat", _stat_as(real, "fast.f-1.py311.nbi", st_uid=other, st_gid=0, st_mode=0o100664))
    assert kernel_cache.distrust(folder, uid=other) == "fast.f-1.py311.nbi is writable by group 0, which has other users"


def test_the_guard_does_not_read_a_cache_every_user_can_write(tmp_path):
    pkg = _package(tmp_path, guarded=True)
    assert _call(tmp_path) == "1"  # cached, in pkg/__pycache__
    (pkg / "__pycache__").chmod(0o777)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", "from kc_pkg import kern; print(kern.f(), type(kern.f._cache).__name__)"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["1", "NullCache"]
    assert out.stderr.strip().splitlines() == [
        f"torobo_sim: numba's kernel cache {pkg / '__pycache__'} is not read: the folder is writable by every user "
        "(the kernels compile in memory)"]
