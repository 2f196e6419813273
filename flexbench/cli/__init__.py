"""The `flexbench` command line. Each command lives in its own module; heavy imports happen inside commands."""
