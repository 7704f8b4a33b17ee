#!/usr/bin/env bash
# The deployable service without libtorch: one archive holding the engine-free `gtpcl-serve`
# binary, ONNX Runtime's library (from PyPI's onnxruntime wheel in .venv, scripts/setup.sh),
# the C++ runtime that library needs (libstdc++, GCC runtime library exception), the licences
# (gtpcl's, ONNX Runtime's with its third-party notices, libstdc++'s, and every Rust crate the
# binary is built from, by its declared licence), the API description and a model.
#
#   scripts/artefact.sh pack MODEL.onnx [OUT.tar.gz]   # default OUT: target/gtpcl-serve.tar.gz
#   scripts/artefact.sh check ARCHIVE [ROOT]           # serve a request from it in a Debian root
#                                                       # made by mmdebstrap (essential packages
#                                                       # only): no Python, no torch, no libstdc++
#
# Unpacked, `gtpcl-serve/bin/gtpcl-serve --model gtpcl-serve/model.onnx` runs anywhere with a
# glibc as new as the build machine's: the binary finds ../lib/libonnxruntime.so* by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:-}; shift || true

pack() {
  local model=$1 out=${2:-target/gtpcl-serve.tar.gz}
  [ -f "$model" ] || { echo "no model $model (gtpcl export --checkpoint C --onnx $model)" >&2; exit 2; }
  local ort_dir
  ort_dir=$(.venv/bin/python -c 'import onnxruntime, os; print(os.path.dirname(onnxruntime.__file__))')
  # GTPCL_PROFILE=debug packs the binary the test build made (CI: no second build).
  local profile=${GTPCL_PROFILE:-release}
  if [ "$profile" = release ]; then cargo build --release --locked -p gtpcl-serve; fi
  local stage
  stage=$(mktemp -d)
  trap 'rm -rf "$stage"' RETURN
  local d=$stage/gtpcl-serve
  mkdir -p "$d/bin" "$d/lib" "$d/licences"
  cp "target/$profile/gtpcl-serve" "$d/bin/"
  strip "$d/bin/gtpcl-serve"
  local lib
  lib=$(ls "$ort_dir"/capi/libonnxruntime.so.* | head -1)
  cp "$lib" "$d/lib/"
  ln -s "$(basename "$lib")" "$d/lib/libonnxruntime.so"
  # ONNX Runtime's C++ runtime, found through its RUNPATH ($ORIGIN): the archive needs only
  # glibc (2.35 or newer is what PyPI's wheel asks) from the machine it runs on.
  local stdcxx
  stdcxx=$(ldd "$lib" | awk '/libstdc\+\+/ {print $3}')
  cp -L "$stdcxx" "$d/lib/"
  cp /usr/share/doc/libstdc++6/copyright "$d/licences/libstdc++-copyright.txt"
  cp "$model" "$d/model.onnx"
  cp crates/serve/openapi.json "$d/"
  cp "$ort_dir/LICENSE" "$d/licences/onnxruntime-LICENSE.txt"
  cp "$ort_dir/ThirdPartyNotices.txt" "$d/licences/onnxruntime-ThirdPartyNotices.txt"
  printf 'gtpcl is licensed under MIT OR Apache-2.0 (see Cargo.toml).\n' > "$d/licences/gtpcl.txt"
  # Every crate in gtpcl-serve's dependency graph, with the licence it declares.
  cargo metadata --locked --format-version 1 --filter-platform "$(rustc -vV | sed -n 's/^host: //p')" \
    | .venv/bin/python -c '
import json, sys
m = json.load(sys.stdin)
pk = {p["id"]: p for p in m["packages"]}
nodes = {n["id"]: n for n in m["resolve"]["nodes"]}
root = next(i for i, p in pk.items() if p["name"] == "gtpcl-serve")
seen, todo = set(), [root]
while todo:
    i = todo.pop()
    if i in seen:
        continue
    seen.add(i)
    # normal (run-time) dependencies only: no build scripts, no dev-dependencies
    todo += [d["pkg"] for d in nodes[i]["deps"] if any(k["kind"] is None for k in d["dep_kinds"])]
for p in sorted((pk[i] for i in seen), key=lambda p: p["name"]):
    print(p["name"], p["version"] + ":", p.get("license") or p.get("license_file") or "(none declared)")
' > "$d/licences/rust-crates.txt"
  cat > "$d/README.txt" <<TXT
gtpcl-serve: the GT-PCL grasp service on ONNX Runtime, without libtorch or Python.

  bin/gtpcl-serve --model model.onnx --addr 127.0.0.1:8080

POST /v1/grasps (JSON, base64 images; openapi.json), GET /v1/model, GET /healthz.
ONNX Runtime is loaded from lib/ (or \$GTPCL_ONNXRUNTIME). Licences: licences/.
TXT
  mkdir -p "$(dirname "$out")"
  tar -C "$stage" -czf "$out.tmp" gtpcl-serve
  mv "$out.tmp" "$out"
  echo "wrote $out: $(du -h "$out" | cut -f1) packed, $(du -sh "$d" | cut -f1) unpacked" \
    "(binary $(du -h "$d/bin/gtpcl-serve" | cut -f1), ONNX Runtime $(du -h "$lib" | cut -f1), model $(du -h "$model" | cut -f1))"
}

check() {
  local archive=$1 root=${2:-target/artefact-root}
  # Where the machine cannot make or enter a root (not root, no Debian mirror), the check
  # says exactly why and stops without failing; a root that is made must serve.
  if [ "$(id -u)" != 0 ]; then
    echo "artefact check skipped: chroot needs root (uid $(id -u))"; return 0
  fi
  if [ ! -x "$root/bin/sh" ]; then
    if ! command -v mmdebstrap >/dev/null; then
      apt-get install -y -qq mmdebstrap >/dev/null 2>"$root.apt.log" \
        || { echo "artefact check skipped: cannot install mmdebstrap: $(tail -1 "$root.apt.log")"; return 0; }
    fi
    # Debian's smallest root: essential packages only (no Python, no curl); the request is sent
    # from outside, over loopback, since the chroot shares the network namespace.
    mmdebstrap --variant=essential --quiet bookworm "$root" 2>"$root.mmdebstrap.log" \
      || { echo "artefact check skipped: mmdebstrap failed: $(tail -1 "$root.mmdebstrap.log")"; rm -rf "$root"; return 0; }
  fi
  for banned in python3 python; do
    if chroot "$root" sh -c "command -v $banned" >/dev/null 2>&1; then
      echo "the root has $banned" >&2; exit 1
    fi
  done
  rm -rf "$root/opt/gtpcl-serve"
  mkdir -p "$root/opt"
  tar -C "$root/opt" -xzf "$archive"
  if find "$root" -xdev \( -name 'libtorch*' -o -name 'libc10*' \) | grep -q .; then
    echo "the root holds libtorch" >&2; exit 1
  fi
  # A machine has /proc (ONNX Runtime reads the CPU's features there); mount it for the run.
  local proc_mounted=""
  if mount -t proc proc "$root/proc" 2>/dev/null; then proc_mounted=1; fi
  local log=$root/tmp/serve.log
  local t0
  t0=$(date +%s.%N)
  chroot "$root" /opt/gtpcl-serve/bin/gtpcl-serve --model /opt/gtpcl-serve/model.onnx --addr 127.0.0.1:0 \
    > "$root/tmp/serve.out" 2> "$log" &
  local pid=$!
  trap 'kill $pid 2>/dev/null || true; wait $pid 2>/dev/null || true; [ -z "$proc_mounted" ] || umount "$root/proc"' RETURN
  local addr=""
  for _ in $(seq 200); do
    addr=$(sed -n 's|^listening on http://||p' "$root/tmp/serve.out")
    [ -n "$addr" ] && break
    sleep 0.05
  done
  [ -n "$addr" ] || { echo "gtpcl-serve did not start:" >&2; cat "$log" >&2; exit 1; }
  .venv/bin/python - "$addr" "$t0" <<'PY'
import base64, io, json, sys, time, urllib.request, zlib, struct
addr, t0 = sys.argv[1], float(sys.argv[2])
def png(w, h):
    raw = b"".join(b"\0" + bytes([(x * 7 + y * 3) % 256 for x in range(w) for _ in range(3)]) for y in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
def png16(w, h, v):
    raw = b"".join(b"\0" + struct.pack(">H", v) * w for _ in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
card = json.load(urllib.request.urlopen(f"http://{addr}/v1/model"))
body = {"rgb": base64.b64encode(png(640, 480)).decode()}
if card["modality"] in ("rgbd", "depth"):
    body["depth"] = base64.b64encode(png16(640, 480, 700)).decode()
if card["modality"] == "depth":
    del body["rgb"]
r = urllib.request.urlopen(urllib.request.Request(f"http://{addr}/v1/grasps", json.dumps(body).encode(), {"Content-Type": "application/json"}))
first = time.time() - t0
d = json.load(r)
assert r.status == 200 and "grasps" in d and "window" in d, d
health = json.load(urllib.request.urlopen(f"http://{addr}/healthz"))
print(json.dumps({"cold_start_to_first_answer_s": round(first, 3), "grasps": len(d["grasps"]),
                  "inference_ms": d["timing_ms"]["inference"], "rss_mib": None if health.get("rss_bytes") is None else round(health["rss_bytes"] / 2**20, 1),
                  "network": card["network"]["network"], "modality": card["modality"]}))
PY
  echo "served from $archive inside $root (no Python, no torch, no libstdc++; /proc $([ -n "$proc_mounted" ] && echo mounted || echo "not mounted")):"
  grep '^engine:' "$log"
}

case $cmd in
  pack) pack "$@" ;;
  check) check "$@" ;;
  *) sed -n '2,12p' "$0" >&2; exit 2 ;;
esac
