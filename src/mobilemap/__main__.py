"""``python -m mobilemap`` runs the command line."""

from mobilemap.cli import main

main()
