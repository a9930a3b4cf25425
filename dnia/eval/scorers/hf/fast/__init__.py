"""What makes ``hf:`` scoring fast and exact: the prefix tree of the prompts, its passes, the reserved KV cache, grouped attention, CPU memory settings."""
