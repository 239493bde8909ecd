from dataclasses import dataclass

import pytest

from omnilab.params import Params, ParamsError, check_positive


@dataclass(frozen=True)
class Inner(Params):
    gain: float = 1.0  # 1

    def __post_init__(self) -> None:
        check_positive("gain", self.gain)


@dataclass(frozen=True)
class Outer(Params):
    speed: float = 0.25  # m/s
    lines: int = 120
    name: str = "spa"
    flag: bool = True
    pair: tuple[float, float] = (1.0, 2.0)
    inner: Inner = Inner()


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_round_trip_through_files(tmp_path, suffix):
    p = Outer(speed=0.5, inner=Inner(gain=3.0), pair=(0.1, 0.2))
    path = p.save(tmp_path / f"p{suffix}")
    assert Outer.load(path) == p


def test_unknown_missing_and_wrong_type_fields_are_named(tmp_path):
    with pytest.raises(ParamsError, match="unknown field.*sped"):
        Outer.from_dict({"sped": 1.0})
    with pytest.raises(ParamsError, match="lines must be an integer"):
        Outer.from_dict({"lines": 1.5})
    with pytest.raises(ParamsError, match="flag must be true or false"):
        Outer.from_dict({"flag": "yes"})
    with pytest.raises(ParamsError, match="inner.gain must be > 0"):
        Outer.from_dict({"inner": {"gain": -1}})


def test_corrupt_and_missing_files_are_named(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ParamsError, match="bad.json: not valid JSON"):
        Outer.load(bad)
    with pytest.raises(ParamsError, match="not found"):
        Outer.load(tmp_path / "nope.yaml")
    with pytest.raises(ParamsError, match="unknown parameter file type"):
        Outer().save(tmp_path / "p.txt")


def test_params_are_frozen():
    p = Outer()
    with pytest.raises(AttributeError):
        p.speed = 1.0  # type: ignore[misc]
    assert p.replace(speed=1.0).speed == 1.0 and p.speed == 0.25
