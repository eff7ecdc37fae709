"""twin.sh's supervisor: its command line, process group, respawn, standbys and hosts."""
