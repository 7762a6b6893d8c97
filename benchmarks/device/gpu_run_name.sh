#!/usr/bin/env bash
# The run directory gpu_call12.sh and gpu_call13.sh share, from UPE (updates per env step,
# default 0.5), BASE_SEED (default 0), FAILURE_RULE (default per_step, the trainer's; the
# runs before session 38 used per_env, then the default), PRESET (default paper), INTEGRATOR
# (default unset), REFINE_CHOICE (default any) and GRID_ORIGIN (default unset: the goal
# box's lower corner): antmaze_u_1m at the defaults; otherwise _upe<UPE> (a dot becomes "p":
# UPE=0.25 gives _upe0p25), _base<BASE_SEED>, _<FAILURE_RULE>, _<PRESET> (a dash becomes
# "_"), _<INTEGRATOR> (lower case), _<REFINE_CHOICE> and _origin<GRID_ORIGIN> (spaces become
# "_", a minus "m": GRID_ORIGIN="-2 -2" gives _originm2_m2) are appended.
upe=${UPE:-0.5}
name=antmaze_u_1m
[ "$upe" != 0.5 ] && name="${name}_upe${upe//./p}"
[ "${BASE_SEED:-0}" != 0 ] && name="${name}_base${BASE_SEED}"
[ "${FAILURE_RULE:-per_step}" != per_step ] && name="${name}_${FAILURE_RULE}"
[ "${PRESET:-paper}" != paper ] && name="${name}_${PRESET//-/_}"
[ -n "${INTEGRATOR:-}" ] && name="${name}_${INTEGRATOR,,}"
[ "${REFINE_CHOICE:-any}" != any ] && name="${name}_${REFINE_CHOICE}"
if [ -n "${GRID_ORIGIN:-}" ]; then o=${GRID_ORIGIN// /_}; name="${name}_origin${o//-/m}"; fi
echo "$name"
