"""smactl controller package."""
