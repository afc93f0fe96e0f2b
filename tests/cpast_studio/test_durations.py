import pytest

from cpast_studio.utils.durations import format_duration, parse_duration


@pytest.mark.parametrize("text, seconds", [("3h30m", 12600), ("90m", 5400), ("45s", 45), ("2d", 172800),
                                           ("1d12h", 129600), ("1h0m5s", 3605), ("5400", 5400), ("1.5h", 5400)])
def test_durations_parse_as_people_write_them(text, seconds):
    assert parse_duration(text) == seconds


@pytest.mark.parametrize("text", ["", "3x", "h", "30m3h", "-5m", "3 h"])
def test_other_text_is_refused(text):
    with pytest.raises(ValueError, match="not a duration"):
        parse_duration(text)


def test_durations_read_in_the_largest_useful_unit():
    assert [format_duration(s) for s in (42, 250, 3725, 36 * 86400)] == ["42 s", "4 min 10 s", "1 h 02 min", "36 days"]
