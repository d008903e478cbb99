"""Each optional part, without its extra installed, is one error that names the extra; a
command says so in one line and exits 2 before it compiles or flies anything."""

import importlib
import sys

import pytest

from uav_rl import extras, render, rendering


def hide(monkeypatch, *modules: str) -> None:
    """Makes `import MODULE` fail as it does where the module is not installed."""
    for name in modules:
        for loaded in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
            monkeypatch.delitem(sys.modules, loaded)
        monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.parametrize(
    "module, extra",
    [("uav_rl.gym_env", "gym"), ("uav_rl.brax_env", "brax")],
)
def test_adapters_name_their_extra(monkeypatch, module, extra):
    hide(monkeypatch, "gymnasium" if extra == "gym" else "brax")
    monkeypatch.delitem(sys.modules, module, raising=False)
    with pytest.raises(extras.MissingExtra, match=rf"pip install 'uav_rl\[{extra}\]'") as e:
        importlib.import_module(module)
    assert "\n" not in str(e.value)


def test_import_uav_rl_without_gymnasium_registers_nothing(monkeypatch):
    """`import uav_rl` works without the gym extra (nothing is registered)."""
    import subprocess

    code = "import sys; sys.modules['gymnasium'] = None; import uav_rl; print('ok')"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]


@pytest.mark.parametrize(
    "path, missing", [("v.mp4", "imageio_ffmpeg"), ("v.mp4", "imageio"), ("v.gif", "PIL")]
)
def test_video_writer_needs_the_render_extra(monkeypatch, tmp_path, path, missing):
    hide(monkeypatch, missing)
    with pytest.raises(extras.MissingExtra, match=r"uav_rl\[render\]"):
        rendering.write_video(None, str(tmp_path / path), 10)
    assert not list(tmp_path.iterdir())  # no substitute written


def test_render_command_stops_before_flying(monkeypatch, tmp_path, capsys):
    hide(monkeypatch, "imageio_ffmpeg")
    flown = []
    monkeypatch.setattr(render, "run", lambda args: flown.append(args))
    with pytest.raises(SystemExit) as e:
        render.main(["--policy", "greedy", "--out", str(tmp_path / "v.mp4")])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and not flown
    assert len(err.splitlines()) == 1 and "uav_rl[render]" in err and "imageio_ffmpeg" in err


def test_export_command_names_its_extra(monkeypatch, tmp_path, capsys):
    from uav_rl import export

    hide(monkeypatch, "jax2onnx")
    with pytest.raises(SystemExit) as e:
        export.main(["pretrained:fast", "--out", str(tmp_path / "p.onnx")])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and "uav_rl[export]" in err
    assert not list(tmp_path.iterdir())


def test_every_extra_is_in_pyproject():
    import pathlib
    import tomllib

    root = pathlib.Path(__file__).resolve().parents[1]
    optional = tomllib.loads((root / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert set(extras.EXTRAS) <= set(optional)
