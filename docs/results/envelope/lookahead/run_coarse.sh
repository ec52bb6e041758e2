#!/bin/sh
# Issue 11, the N = 25 aperture plan problem: coarse-grid Table VI (3x3x3x3, 81 points,
# 9 inside E_p), flown from a frozen copy of the worktree ($SRC, made by the caller:
# flightctl/, config/, sitl/), outputs into $OUT. Resumable.
#   base   main's controller (task_tube_gains=input-tubes is main's task-tube code path)
#   laT    + aperture_lookahead_s=T
#   final  + aperture_lookahead_s=T with the branch's default task_tube_gains (all-stages);
#          st-mpc only (the setting moves nothing else)
cd "$SRC" || exit 1
camp() { echo "$(date +%T) start $*"; python -m flightctl.cli campaign --workers 2 --no-plots \
  --grid 3x3x3x3 --scenario aperture "$@"; echo "$(date +%T) end rc=$?"; }
for S in ${SETTINGS:-25:0.02 25:0.05 35:0.02 35:0.05}; do
  N=${S%%:*}; Q=${S##*:}; D=$OUT/N$N-Qv$Q
  for V in ${VARIANTS:-base la0.1}; do
    case $V in
      base) camp --controllers mpc,st-mpc,zoro --set horizon=$N --set weights.velocity=$Q \
              --set task_tube_gains=input-tubes --out $D/base ;;
      la*) camp --controllers ${LA_CONTROLLERS:-mpc,st-mpc,zoro} --set horizon=$N \
              --set weights.velocity=$Q --set task_tube_gains=input-tubes \
              --set aperture_lookahead_s=${V#la} --out $D/$V ;;
      final*) camp --controllers st-mpc --set horizon=$N --set weights.velocity=$Q \
              --set aperture_lookahead_s=${V#final} --out $D/$V ;;
    esac
  done
done
echo ALLDONE
