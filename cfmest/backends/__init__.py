"""Optional cross-checks against other physics engines (MuJoCo)."""
