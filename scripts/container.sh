#!/usr/bin/env bash
# The container of the grasp service without libtorch, from Debian packages only: a base made
# by mmdebstrap (essential packages), the image built from deploy/Containerfile with the
# artefact (scripts/artefact.sh), then run and its healthcheck and one request answered.
#
#   scripts/container.sh ARCHIVE [podman|docker]
#
# Prints each step; where this machine cannot build or run a container, the exact error of
# the step that failed is the output and the exit status is 3 (no container here), not 1.
set -uo pipefail
cd "$(dirname "$0")/.."
archive=${1:?usage: scripts/container.sh ARCHIVE [podman|docker]}
tool=${2:-podman}
work=$(mktemp -d)
trap 'rm -rf "$work"; $tool rm -f gtpcl-check >/dev/null 2>&1 || true' EXIT
no_container() { echo "no container on this machine: $1 failed:"; sed 's/^/  /' "$work/err"; exit 3; }

echo "== $tool: $($tool --version 2>&1 | head -1)"
if ! $tool image exists localhost/gtpcl-base:bookworm 2>/dev/null; then
  echo "== base: mmdebstrap --variant=essential bookworm | $tool import"
  mmdebstrap --variant=essential --quiet bookworm "$work/base.tar" 2>"$work/err" || no_container mmdebstrap
  $tool import "$work/base.tar" localhost/gtpcl-base:bookworm >/dev/null 2>"$work/err" || no_container "$tool import"
fi
mkdir -p "$work/ctx"
tar -C "$work/ctx" -xzf "$archive"
echo "== build deploy/Containerfile"
$tool build -q -f deploy/Containerfile -t localhost/gtpcl-serve:latest "$work/ctx" >/dev/null 2>"$work/err" \
  || no_container "$tool build"
$tool image inspect localhost/gtpcl-serve:latest --format 'image {{.Id}} {{.Size}} bytes' 2>/dev/null | cut -c1-90
echo "check-token" > "$work/token"
echo "== run"
# Each OCI runtime the machine has, in turn (podman's default crun, then runc).
ran=""
: > "$work/errs"
for rt in "" runc; do
  [ -z "$rt" ] || command -v "$rt" >/dev/null || continue
  if $tool ${rt:+--runtime $rt} run -d --name gtpcl-check -p 127.0.0.1:18080:8080 \
      -v "$work/token:/run/secrets/gtpcl-token:ro" localhost/gtpcl-serve:latest >/dev/null 2>"$work/err"; then
    ran=1; break
  fi
  { echo "${rt:-default runtime}: $(cat "$work/err")"; } >> "$work/errs"
  $tool rm -f gtpcl-check >/dev/null 2>&1 || true
done
if [ -z "$ran" ]; then mv "$work/errs" "$work/err"; no_container "$tool run"; fi
for _ in $(seq 60); do
  $tool healthcheck run gtpcl-check >/dev/null 2>&1 && break
  sleep 0.5
done
$tool healthcheck run gtpcl-check 2>"$work/err" || { $tool logs gtpcl-check > "$work/err" 2>&1; no_container "healthcheck"; }
echo "== healthcheck answered: healthy"
curl -sf -H "Authorization: Bearer check-token" http://127.0.0.1:18080/v1/model | head -c 120; echo
$tool logs gtpcl-check 2>&1 | grep '^engine:'
