#!/usr/bin/env bash
# Installs MuJoCo 3.17.0 (the shared library and its C headers) and Gymnasium 1.4.0's locomotion
# model XMLs into third_party/mujoco/, taken from the PyPI wheels `mujoco==3.17.0` and
# `gymnasium==1.4.0` (see shared/spec/platform.md §1). Nothing else is downloaded, and nothing is
# installed into Python: the wheels are only unzipped. Idempotent: a finished install (marked by
# third_party/mujoco/.complete) is left alone. `scripts/test.sh` runs this first; maple-env's
# `mujoco` feature links against the result through .cargo/config.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST="third_party/mujoco"
MUJOCO_VERSION="3.17.0"
GYMNASIUM_VERSION="1.4.0"
STAMP="$DEST/.complete"
if [[ -f "$STAMP" && "$(cat "$STAMP")" == "mujoco==$MUJOCO_VERSION gymnasium==$GYMNASIUM_VERSION" ]]; then
    exit 0
fi
PY="${PYTHON:-python3}"
WHEELS="$DEST/wheels"
mkdir -p "$WHEELS" "$DEST/lib" "$DEST/assets"
if ! ls "$WHEELS"/mujoco-"$MUJOCO_VERSION"-*.whl >/dev/null 2>&1; then
    "$PY" -m pip download --quiet --disable-pip-version-check "mujoco==$MUJOCO_VERSION" \
        --no-deps --only-binary=:all: -d "$WHEELS"
fi
if ! ls "$WHEELS"/gymnasium-"$GYMNASIUM_VERSION"-*.whl >/dev/null 2>&1; then
    "$PY" -m pip download --quiet --disable-pip-version-check "gymnasium==$GYMNASIUM_VERSION" \
        --no-deps --only-binary=:all: -d "$WHEELS"
fi
MJ_WHL="$(ls "$WHEELS"/mujoco-"$MUJOCO_VERSION"-*.whl | head -n1)"
GYM_WHL="$(ls "$WHEELS"/gymnasium-"$GYMNASIUM_VERSION"-*.whl | head -n1)"
# Unzip with Python's zipfile (always present with pip; `unzip` may not be installed).
"$PY" - "$MJ_WHL" "$GYM_WHL" "$DEST" <<'PYEOF'
import os, shutil, sys, zipfile
mj, gym, dest = sys.argv[1:4]
with zipfile.ZipFile(mj) as z:
    names = z.namelist()
    lib = [n for n in names if n.endswith("libmujoco.so.3.17.0")]
    assert lib, "libmujoco.so.3.17.0 not in the mujoco wheel"
    with z.open(lib[0]) as src, open(os.path.join(dest, "lib", "libmujoco.so.3.17.0"), "wb") as out:
        shutil.copyfileobj(src, out)
    for n in names:
        if n.startswith("mujoco/include/") and not n.endswith("/"):
            target = os.path.join(dest, "include", n[len("mujoco/include/"):])
            os.makedirs(os.path.dirname(target), exist_ok=True)
            with z.open(n) as src, open(target, "wb") as out:
                shutil.copyfileobj(src, out)
with zipfile.ZipFile(gym) as z:
    for xml in ("hopper.xml", "half_cheetah.xml", "walker2d.xml", "walker2d_v5.xml"):
        with z.open("gymnasium/envs/mujoco/assets/" + xml) as src, open(os.path.join(dest, "assets", xml), "wb") as out:
            shutil.copyfileobj(src, out)
PYEOF
ln -sfn libmujoco.so.3.17.0 "$DEST/lib/libmujoco.so"
echo "mujoco==$MUJOCO_VERSION gymnasium==$GYMNASIUM_VERSION" > "$STAMP"
echo "setup_mujoco: installed MuJoCo $MUJOCO_VERSION and Gymnasium $GYMNASIUM_VERSION assets in $DEST"
