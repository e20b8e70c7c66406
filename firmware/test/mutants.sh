#!/bin/bash
# Firmware mutants the tests must kill (docs/firmware.md, "Mutants"): each is built
# from a copy of firmware/ in a temporary folder, never in the tree, and run against
# the tests that must catch it. Exits 1 if one survives.
#   firmware/test/mutants.sh            all
#   firmware/test/mutants.sh NAME...    some
# Run from a shell with env.sh sourced, after `make firmware`.
set -u
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
WORK=$(mktemp -d /tmp/ballplate-fw-mutants.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
survived=0

# name | file | tests (host, or a pytest -k filter) | from | to
mutant() {
    local name=$1 file=$2 tests=$3 from=$4 to=$5
    if [ ${#SELECTED[@]} -gt 0 ] && [[ ! " ${SELECTED[*]} " =~ " $name " ]]; then return; fi
    local dir=$WORK/$name
    mkdir -p "$dir"
    cp -r "$ROOT/firmware/src" "$ROOT/firmware/test" "$ROOT/firmware/Makefile" "$dir/"
    python3 - "$dir/$file" "$from" "$to" <<'PY' || { echo "$name: does not apply"; survived=1; return; }
import sys
path, a, b = sys.argv[1:]
s = open(path).read()
assert a in s, a
open(path, "w").write(s.replace(a, b, 1))
PY
    local log=$dir/log ok
    if [ "$tests" = host ]; then
        make -s -C "$dir" VECTORS="$ROOT/docs/protocol_vectors.json" check > "$log" 2>&1
    else
        make -s -C "$dir" build/firmware.elf > "$log" 2>&1 && (cd "$ROOT" && \
            BALLPLATE_FIRMWARE_ELF=$dir/build/firmware.elf python -m pytest -x -q \
            tests/integration/test_firmware_in_the_loop.py -k "$tests" >> "$log" 2>&1)
    fi
    ok=$?
    if [ $ok = 5 ]; then  # pytest selected no test: nothing was run against the mutant
        echo "NOT RUN  $name: no test matches -k \"$tests\""
        survived=1
    elif [ $ok = 0 ]; then
        echo "SURVIVED $name"
        survived=1
    else
        echo "killed   $name: $(grep -m1 -E '^(E  |FAIL)|runtime error' "$log" | cut -c1-110)"
    fi
}

SELECTED=("$@")
mutant cobs_extra_block src/bp_protocol.c host "if (i + 1 == len)" "if (0)"
mutant overrun_off_by_one src/bp_protocol.c host "if (d->len == BP_MAX_ENCODED) {" "if (d->len == BP_MAX_ENCODED + 1) {"
mutant config_field_swapped src/bp_protocol.c host "put16(p + 12 + 2 * i, m->pulse_max_us[i]);" "put16(p + 12 + 2 * i, m->pulse_min_us[i]);"
mutant version_counted_as_type src/bp_protocol.c host "d->stats.version_mismatches++;" "d->stats.unknown_types++;"
mutant slew_step_plus_one src/bp_device.c host "if (want > prev && want - prev > step)" "if (want > prev && want - prev > step + 1)"
mutant pulse_min_of_servo_x src/bp_device.c host "uint16_t lo = c->pulse_min_us[axis]," "uint16_t lo = c->pulse_min_us[0],"
mutant pressure_unclamped src/bp_device.c host "return p < 0 ? 0u : (p > (int32_t)BP_ADC_MAX ? BP_ADC_MAX : (uint16_t)p);" "return (uint16_t)p;"
mutant watchdog_never_trips src/main.cpp faults "        watchdog = 1;
        trips++;" "        trips += 0;"
mutant watchdog_timeout_x5 src/main.cpp faults "(uint32_t)config.watchdog_timeout_ms * 1000u" "(uint32_t)config.watchdog_timeout_ms * 5000u"
mutant crc_errors_not_reported src/main.cpp faults "    s.crc_errors = st->crc_errors;" "    s.crc_errors = 0;"
mutant framing_errors_not_reported src/main.cpp faults "    s.framing_errors = (uint16_t)(st->framing + st->overruns);" "    s.framing_errors = (uint16_t)(st->overruns);"
mutant command_seq_not_echoed src/main.cpp echo "    s.command_seq = command_seq;" "    s.command_seq = 0;"
mutant command_seq_echoed_a_sample_late src/main.cpp echo "    s.command_seq = command_seq;" "    static uint16_t stale_seq; s.command_seq = stale_seq; stale_seq = command_seq;"
mutant sample_period_from_loop src/main.cpp own_clock "    next_y_us += config.sample_period_us;
    /* Late" "    next_y_us = micros_now() + config.sample_period_us;
    /* Late"
exit $survived
