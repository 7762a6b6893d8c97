#!/usr/bin/env bash
# The run directory gpu_call12.sh and gpu_call13.sh share, from UPE (updates per env step,
# default 0.5) and BASE_SEED (default 0): antmaze_u_1m at the defaults, as the runs made before
# either existed; otherwise _upe<UPE> (a dot becomes "p": UPE=0.25 gives _upe0p25) and
# _base<BASE_SEED> are appended.
upe=${UPE:-0.5}
name=antmaze_u_1m
[ "$upe" != 0.5 ] && name="${name}_upe${upe//./p}"
[ "${BASE_SEED:-0}" != 0 ] && name="${name}_base${BASE_SEED}"
echo "$name"
