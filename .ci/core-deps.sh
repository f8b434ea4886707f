#!/usr/bin/env bash
# ctrail-core may depend directly only on these crates (issue 2).
set -euo pipefail
allowed="heapless libm micromath nalgebra postcard rand_core serde"
direct=$(cargo tree -p ctrail-core -e normal --depth 1 --prefix none --features micromath \
  | tail -n +2 | awk '{print $1}' | sort -u)
echo "direct dependencies: $(echo $direct)"
for crate in $direct; do
  case " $allowed " in
    *" $crate "*) ;;
    *) echo "ctrail-core depends on $crate, which is not allowed"; exit 1 ;;
  esac
done
