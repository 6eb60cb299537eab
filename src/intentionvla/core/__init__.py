"""The ground floor: the contracts every stage shares, importing nothing else of the
package. `schema` (cameras, image size, control rate, state/action layout, recorded
features), `grammar` (the compact reasoning: write, read, enumerate), `prompts` (the one
prompt function), `policy_types` (the registry), `projection` (pinhole, no MuJoCo),
`atomic` (crash-safe writes) and `video` (MP4 IO)."""
