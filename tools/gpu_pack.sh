#!/usr/bin/env bash
# Packs what tools/gpu_run.sh runs on a machine with a Vulkan GPU and no network (it builds
# nothing there): the release binary, the op-case test executables of `cargo test --release
# --no-run`, the Vulkan loader (libvulkan.so.1, for a machine that has only the driver), the run
# script and a manifest, into one folder and a .tar.gz of it. Debug info is stripped (symbols
# stay, for backtraces) so the pack stays small enough to carry (tens of MB).
#
#   tools/gpu_pack.sh [--out DIR] [--tests "PKG:TARGET ..."] [--all-tests] [--no-build]
#
#   --out DIR     the pack folder (default target/gpu_pack); DIR.tar.gz is written next to it
#   --tests LIST  test targets to pack, as package:target (default: the op-case tests,
#                 "huprior3r:ops huprior3r-engine:roofline")
#   --all-tests   every test executable of the workspace (large)
#   --no-build    use what target/release already holds (fails if a file is missing)
set -euo pipefail
cd "$(dirname "$0")/.."

out=target/gpu_pack
tests="huprior3r:ops huprior3r-engine:roofline"
all=0
build=1
while [ $# -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --tests) tests="$2"; shift 2 ;;
        --all-tests) all=1; shift ;;
        --no-build) build=0; shift ;;
        -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
        *) echo "gpu_pack: unknown argument $1" >&2; exit 2 ;;
    esac
done

if [ "$build" = 1 ]; then
    cargo build --release --locked --bin huprior3r
fi
# The test executables, as "package target path" lines, from cargo's own build messages (with
# --no-build cargo still answers from its fingerprints, building only what is stale).
list=$(mktemp)
trap 'rm -f "$list"' EXIT
cargo test --release --locked --no-run --message-format=json 2>/dev/null | python3 -c '
import json, sys
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") != "compiler-artifact" or not m.get("profile", {}).get("test") or not m.get("executable"):
        continue
    # package_id: "path+file:///…/crates/engine#huprior3r-engine@0.1.0", "…/foo#0.1.0" when the
    # folder is the package name, or (older cargo) "name 0.1.0 (path+file://…)"
    pid = m["package_id"]
    if "#" not in pid:
        pkg = pid.split()[0]
    else:
        frag = pid.split("#", 1)[1]
        pkg = frag.split("@")[0] if "@" in frag else pid.split("#")[0].rstrip("/").split("/")[-1]
    t = m["target"]
    name = t["name"] if "test" in t["kind"] else t["name"] + "-unit"
    print(pkg, name, m["executable"])
' >"$list"

rm -rf "$out"
mkdir -p "$out/bin" "$out/tests" "$out/lib"
strip_copy() { # src dst: copy without debug info (objcopy keeps the symbol table)
    if command -v objcopy >/dev/null 2>&1; then
        objcopy --strip-debug "$1" "$2"
    else
        cp "$1" "$2"
    fi
    chmod +x "$2"
}
strip_copy target/release/huprior3r "$out/bin/huprior3r"
packed=()
while read -r pkg name exe; do
    want=0
    if [ "$all" = 1 ]; then want=1; fi
    for t in $tests; do
        if [ "$t" = "$pkg:$name" ]; then want=1; fi
    done
    if [ "$want" = 1 ]; then
        strip_copy "$exe" "$out/tests/${pkg}__${name}"
        packed+=("$pkg:$name")
    fi
done <"$list"
if [ "$all" = 0 ]; then
    for t in $tests; do
        if ! printf '%s\n' "${packed[@]}" | grep -qx "$t"; then
            echo "gpu_pack: no test executable for $t (cargo listed: $(awk '{printf "%s:%s ", $1, $2}' "$list"))" >&2
            exit 1
        fi
    done
fi

# The loader: the file behind ldconfig's libvulkan.so.1, under that soname.
loader=$(ldconfig -p 2>/dev/null | awk '/libvulkan\.so\.1 .*x86-64/ {print $NF; exit}')
if [ -n "$loader" ] && [ -e "$loader" ]; then
    cp -L "$loader" "$out/lib/libvulkan.so.1"
else
    echo "gpu_pack: warning: no libvulkan.so.1 in ldconfig -p; the pack relies on the target's loader" >&2
fi
cp tools/gpu_run.sh "$out/gpu_run.sh"
chmod +x "$out/gpu_run.sh"

commit=$(git rev-parse HEAD 2>/dev/null || echo unknown)
dirty=$(git status --porcelain --untracked-files=no 2>/dev/null | grep -q . && echo true || echo false)
{
    echo "commit $commit"
    echo "dirty $dirty"
    echo "built $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(uname -srm)"
    echo "build_cpu $(awk -F': ' '/^model name/ {print $2; exit}' /proc/cpuinfo)"
    echo "rustc $(rustc --version 2>/dev/null || echo unknown)"
    echo "loader $( [ -e "$out/lib/libvulkan.so.1" ] && echo "$loader" || echo none)"
    for t in "${packed[@]}"; do echo "test $t"; done
} >"$out/MANIFEST"
(cd "$out" && find . -type f ! -name SHA256SUMS -print0 | sort -z | xargs -0 sha256sum >SHA256SUMS)

tar -C "$(dirname "$out")" -czf "$out.tar.gz" "$(basename "$out")"
echo "gpu_pack: $out ($(du -sh "$out" | cut -f1)), $out.tar.gz ($(du -h "$out.tar.gz" | cut -f1))"
echo "gpu_pack: tests: ${packed[*]}"
