"""Serving: an openpi-compatible websocket policy server (`server`), its hardened wire
format (`protocol`), observation schemas (`schema`), the action safety gate (`safety`) and
a client (`client`). Episodes through a server (`sim rollout`, `eval --policy ws://`) are
eval's. See docs/serving.md."""
