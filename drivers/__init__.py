"""smactl drivers package."""
