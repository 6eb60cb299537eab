"""Serving: an openpi-compatible websocket policy server (`server`), its hardened wire
format (`protocol`), observation schemas (`schema`), the action safety gate (`safety`),
a client (`client`), the action-chunk broker (`broker`) and the network rollout
(`rollout`). See docs/serving.md."""
