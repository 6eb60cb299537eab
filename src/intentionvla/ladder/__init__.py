"""The diagnostic ladder: rungs that condition the policy's own action expert on ever less
privileged inputs (true state -> frozen vision -> the full VLM); see run.py."""
