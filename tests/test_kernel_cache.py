import numba

from enclosed_mass import _kernel_cache


def test_notice_once_at_the_first_compilation_of_a_package_kernel(capsys, monkeypatch):
    _kernel_cache.install()
    monkeypatch.setitem(_kernel_cache._state, "noticed", False)
    ns = {"__name__": "enclosed_mass._probe"}
    exec("def f(x):\n    return x + 1\ndef g(x):\n    return x * 2\n", ns)
    assert numba.njit(ns["f"])(1) == 2
    assert numba.njit(ns["g"])(2) == 4
    err = capsys.readouterr().err
    assert err.count(_kernel_cache.NOTICE) == 1


def test_no_notice_for_other_code(capsys, monkeypatch):
    _kernel_cache.install()
    monkeypatch.setitem(_kernel_cache._state, "noticed", False)
    assert numba.njit(lambda x: x - 1)(3) == 2
    assert _kernel_cache.NOTICE not in capsys.readouterr().err


def test_user_cache_is_seeded_from_the_shipped_files(tmp_path, monkeypatch):
    _kernel_cache.install()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    locator = _kernel_cache._state["locator"]
    from enclosed_mass import combustion_metrics as mod

    shipped = _kernel_cache.PACKAGE_DIR / "__pycache__"
    shipped.mkdir(exist_ok=True)
    probe = shipped / "combustion_metrics.seedprobe-1.py311.nbi"
    probe.write_bytes(b"x")
    try:
        loc = locator.from_function(mod.imep, mod.__file__)
    finally:
        probe.unlink()
    assert loc.get_cache_path().startswith(str(tmp_path / "xdg" / "enclosed-mass"))
    assert [p.name for p in (tmp_path / "xdg").rglob("*.seedprobe-*")] == [probe.name]
    assert locator.from_function(test_no_notice_for_other_code, __file__) is None  # not the package's
