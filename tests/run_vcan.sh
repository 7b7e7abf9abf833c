#!/usr/bin/env bash
# Run the vcan test suite (native vcan if the host has it, else under UML).
# Usage: tests/run_vcan.sh [PYTEST ARGS...]   (see tests/uml/run_in_uml.sh)
exec "$(dirname "${BASH_SOURCE[0]}")/uml/run_in_uml.sh" "$@"
