"""Serving: an openpi-compatible websocket policy server (`server`), observation schemas
(`schema`) and the action safety gate (`safety`); its wire format and client are the
`intentionvla.client` package, which users and eval import without the server. Episodes
through a server (`sim rollout`, `eval --policy ws://`) are eval's. See docs/serving.md."""
