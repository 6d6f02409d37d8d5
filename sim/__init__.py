"""smactl sim package."""
