#!/usr/bin/env bash
# The run directory gpu_call12.sh and gpu_call13.sh share for UPE (updates per env step,
# default 0.5): antmaze_u_1m at 0.5, as the runs made before UPE existed; antmaze_u_1m_upe<UPE>
# otherwise (a dot becomes "p": UPE=0.25 gives antmaze_u_1m_upe0p25).
upe=${UPE:-0.5}
case "$upe" in
  0.5) echo antmaze_u_1m ;;
  *) echo "antmaze_u_1m_upe${upe//./p}" ;;
esac
