import pytest

from mrta.host import HIGH_STEAL, StealMeter, cpu_times, describe

LINE = "cpu  {user} 0 {system} {idle} 0 0 0 {steal} 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n"


def write(path, **ticks):
    path.write_text(LINE.format(**ticks))


def test_cpu_times_reads_steal_and_the_total_of_the_first_eight_columns(tmp_path):
    stat = tmp_path / "stat"
    write(stat, user=100, system=20, idle=300, steal=80)
    assert cpu_times(stat) == (80, 500)


@pytest.mark.parametrize("text", ["", "intr 1 2 3\n", "cpu 1 2 3 4\n"])
def test_cpu_times_is_none_without_a_full_cpu_line(tmp_path, text):
    stat = tmp_path / "stat"
    stat.write_text(text)
    assert cpu_times(stat) is None
    assert cpu_times(tmp_path / "absent") is None


def test_steal_meter_gives_the_stolen_fraction_between_reads(tmp_path):
    stat = tmp_path / "stat"
    write(stat, user=100, system=0, idle=100, steal=0)
    meter = StealMeter(stat)
    write(stat, user=160, system=0, idle=100, steal=40)  # 100 ticks passed, 40 of them stolen
    assert meter.fraction() == pytest.approx(0.4)
    write(stat, user=250, system=0, idle=100, steal=50)  # 100 more, 10 stolen
    assert meter.fraction() == pytest.approx(0.1)
    assert meter.fraction() is None  # no tick since the last read
    assert StealMeter(tmp_path / "absent").fraction() is None


def test_describe_flags_a_busy_host():
    assert "high" in describe(HIGH_STEAL + 0.01) and "high" not in describe(HIGH_STEAL / 2)
    assert "not measured" in describe(None)
