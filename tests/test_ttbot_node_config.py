"""The nodes' config: what `ttbot trials` hands a node process comes back as it was; node config files load
as every config does (TOML, YAML; JSON as before); `TrialsConfig` shares the nodes' settings."""

from __future__ import annotations

import dataclasses

import pytest

from ttbot.errors import ConfigError
from ttbot.nodes.config import NodeConfig, NodeSettings
from ttbot.trials import TrialsConfig


def test_a_node_config_comes_back_from_its_json():
    config = NodeConfig(prefix="tt/w1", predictor="physics", target=(0.8, -0.2), latency_s=1e-5, free=True)
    assert NodeConfig.from_json(config.to_json(), "stdin") == config


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("node.json", '{"prefix": "lab", "target": [0.8, 0.1], "free": true}'),
        ("node.toml", 'prefix = "lab"\ntarget = [0.8, 0.1]\nfree = true\n'),
        ("node.yaml", "prefix: lab\ntarget: [0.8, 0.1]\nfree: true\n"),
    ],
)
def test_node_config_files_load_in_json_toml_and_yaml(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    assert NodeConfig.from_file(path) == NodeConfig(prefix="lab", target=(0.8, 0.1), free=True)


def test_a_node_config_with_an_unknown_key_or_bad_json_is_refused_naming_its_source(tmp_path):
    path = tmp_path / "node.json"
    path.write_text('{"prefix": "lab", "latency": 0.1}')
    with pytest.raises(ConfigError, match=r"node.json: unknown keys \['latency'\]"):
        NodeConfig.from_file(path)
    with pytest.raises(ConfigError, match="stdin: not a node config"):
        NodeConfig.from_json("{", "stdin")
    with pytest.raises(ConfigError, match="NodeConfig.predictor = 'magic': must be physics, lstm or hybrid"):
        NodeConfig.from_json('{"predictor": "magic"}', "stdin")


def test_the_trials_hand_their_nodes_the_settings_they_share():
    trials = TrialsConfig(rig="r.yaml", robot="kr6_rail", predictor="lstm", target=(0.7, 0.3), realtime=True)
    node = trials.node_config("tt/w0")
    shared = [f.name for f in dataclasses.fields(NodeSettings)]
    assert {k: getattr(node, k) for k in shared} == {**trials.node_settings(), "prefix": "tt/w0"}
    assert node.latency_s == trials.perception_latency_s + trials.actuation_latency_s and node.free
    assert (TrialsConfig().timeout_s, NodeConfig().timeout_s) == (60.0, 30.0)  # each its own default
    with pytest.raises(ConfigError, match="camera_mode = 'x': must be projected, drawn or rendered"):
        TrialsConfig(camera_mode="x")


def test_trials_play_the_full_table_rig_unless_told_otherwise_and_their_nodes_load_the_same():
    """With no rig named, the trials' world and every node they start load the bundled `full_table`
    rig (a pair over each half), not the robot's pair alone that a lone node defaults to."""
    from perception.rig import bundled_rig_path, load_rig

    default = TrialsConfig()
    assert default.rig_file() == str(bundled_rig_path("full_table"))
    assert default.node_config("tt/w0").rig == default.rig_file()
    assert len(load_rig(default.rig_file()).pairs) == 2
    assert TrialsConfig(rig="r.yaml").node_config("tt/w0").rig == "r.yaml"
    assert NodeConfig().rig == ""  # a node on its own: the bundled default pair
