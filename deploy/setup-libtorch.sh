#!/usr/bin/env bash
# Puts a CPU-usable libtorch 2.13.0 (what tch 0.26 needs) into .libtorch/ at the repository root,
# taken from PyPI's torch wheel (the libtorch download site is unreachable from these machines).
# Idempotent: does nothing when .libtorch/ already holds this version. Atomic: builds in a temp
# folder and renames it into place, so an interrupted run leaves no half-made .libtorch/.
#
# Wheels are cached in .libtorch-cache/ (git-ignored); set SWARMRL_WHEEL_CACHE to use another
# folder. Needs python3 with pip, and cc.
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
dest="$root/.libtorch"
want_version="2.13.0"
cache="${SWARMRL_WHEEL_CACHE:-$root/.libtorch-cache}"

die() { echo "setup-libtorch: error: $*" >&2; exit 1; }

if [ -f "$dest/build-version" ] && [ -f "$dest/lib/libtorch_cpu.so" ] \
   && grep -q "^${want_version}" "$dest/build-version"; then
  echo "setup-libtorch: libtorch $(cat "$dest/build-version") already in .libtorch/"
  exit 0
fi

command -v python3 >/dev/null || die "python3 is needed (to download the torch wheel from PyPI)"
python3 -m pip --version >/dev/null 2>&1 || die "pip is needed: python3 -m ensurepip, or apt-get install python3-pip"
command -v cc >/dev/null || die "a C compiler (cc) is needed to build the libtorch.so stub"

mkdir -p "$cache"
requirements="$(mktemp)"
trap 'rm -f "$requirements"' EXIT
cat > "$requirements" <<'REQ'
torch==2.13.0 --hash=sha256:60fcdcb2f3876e21146cb4524ef06397d727ca9ad5f020818547e25075fe3cb7
nvidia-cuda-runtime==13.0.96 --hash=sha256:7f82250d7782aa23b6cfe765ecc7db554bd3c2870c43f3d1821f1d18aebf0548
nvidia-cuda-cupti==13.0.85 --hash=sha256:4eb01c08e859bf924d222250d2e8f8b8ff6d3db4721288cf35d14252a4d933c8
REQ

echo "setup-libtorch: downloading the torch ${want_version} wheel (about 530 MB, cached in ${cache})"
python3 -m pip download --quiet --no-deps --only-binary=:all: --require-hashes \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_25_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 \
  --python-version 3.11 --abi cp311 \
  -d "$cache" -r "$requirements" \
  || die "pip download failed (is PyPI reachable? see the message above)"

work="$(mktemp -d "$root/.libtorch.tmp.XXXXXX")"
chmod 755 "$work"
trap 'rm -f "$requirements"; rm -rf "$work"' EXIT

python3 - "$cache" "$work" <<'PY'
import glob, os, re, shutil, sys, zipfile

cache, work = sys.argv[1], sys.argv[2]

def wheel(prefix):
    found = sorted(glob.glob(os.path.join(cache, prefix + "-*.whl")))
    if not found:
        sys.exit(f"setup-libtorch: error: no {prefix} wheel in {cache}")
    return found[-1]

def extract(zf, member, target):
    os.makedirs(os.path.dirname(target), exist_ok=True)
    with zf.open(member) as src, open(target, "wb") as dst:
        shutil.copyfileobj(src, dst, 1 << 20)

os.makedirs(os.path.join(work, "lib"))
with zipfile.ZipFile(wheel("torch-2.13.0")) as zf:
    names = zf.namelist()
    for name in names:
        if name.startswith("torch/include/") and not name.endswith("/"):
            extract(zf, name, os.path.join(work, "include", name[len("torch/include/"):]))
    for lib in ("libtorch_cpu.so", "libc10.so", "libgomp.so.1"):
        member = "torch/lib/" + lib
        if member not in names:
            sys.exit(f"setup-libtorch: error: {member} is not in the torch wheel")
        extract(zf, member, os.path.join(work, "lib", lib))
    version = re.search(r"__version__\s*=\s*'([^']+)'", zf.read("torch/version.py").decode()).group(1)
    with open(os.path.join(work, "build-version"), "w") as f:
        f.write(version + "\n")
for prefix, lib in (("nvidia_cuda_runtime", "libcudart.so.13"), ("nvidia_cuda_cupti", "libcupti.so.13")):
    with zipfile.ZipFile(wheel(prefix)) as zf:
        member = "nvidia/cu13/lib/" + lib
        if member not in zf.namelist():
            sys.exit(f"setup-libtorch: error: {member} is not in the {prefix} wheel")
        extract(zf, member, os.path.join(work, "lib", lib))
PY

# The wheel's libtorch.so only pulls in the 470 MB CUDA library; an empty stub with the same
# soname satisfies the linker, and everything the CPU build needs is in libtorch_cpu.so.
cc -shared -fPIC -Wl,-soname,libtorch.so -x c /dev/null -o "$work/lib/libtorch.so"
ln -s libgomp.so.1 "$work/lib/libgomp.so"

rm -rf "$dest"
mv "$work" "$dest"
trap 'rm -f "$requirements"' EXIT
echo "setup-libtorch: libtorch $(cat "$dest/build-version") ready in .libtorch/ ($(du -sh "$dest" | cut -f1))"
