"""config.yml round trip, configs from older versions, and foreign files."""

import pytest

from cpast_method.neus_w_methods import neus_w_fast_trainer_config
from cpast_studio.utils.config_io import load_config, save_config
from cpast_studio.utils.errors import CpastUserError


def test_round_trip_keeps_every_setting(tmp_path):
    config = neus_w_fast_trainer_config()
    config.pipeline.model.geometry_loss = "dense"
    save_config(config, tmp_path / "config.yml")
    loaded = load_config(tmp_path / "config.yml")
    assert loaded == config


def test_fields_added_since_the_config_was_written_get_their_defaults(tmp_path):
    config = neus_w_fast_trainer_config()
    path = tmp_path / "config.yml"
    save_config(config, path)
    text = path.read_text()
    assert "train_image_names: []\n" in text and "geometry_loss: none\n" in text
    path.write_text(text.replace("      train_image_names: []\n", "").replace("    geometry_loss: none\n", ""))
    loaded = load_config(path)
    assert loaded.pipeline.datamanager.dataparser.train_image_names == []
    assert loaded.pipeline.model.geometry_loss == "none"


def test_foreign_or_missing_config_is_a_user_error(tmp_path):
    (tmp_path / "other.yml").write_text("!!python/object:no_such_module.Config {a: 1}\n")
    with pytest.raises(CpastUserError, match="other.yml: not a config.yml of this cpast version"):
        load_config(tmp_path / "other.yml")
    (tmp_path / "plain.yml").write_text("a: 1\n")
    with pytest.raises(CpastUserError, match="plain.yml: not a cpast training config"):
        load_config(tmp_path / "plain.yml")
    with pytest.raises(CpastUserError, match="missing.yml: config file not found"):
        load_config(tmp_path / "missing.yml")
