# One process (distributed.enabled = false, the default).
