#!/usr/bin/env bash
# make docker-test: prove that the Dockerfile builds and that the image runs the demo.
#
# No Docker engine runs on the project's machines, but podman does. Steps:
#   1. install podman, runc and mmdebstrap from apt if missing (we run as root);
#   2. make a local Debian base with python3 by mmdebstrap and `podman import` it
#      (cached: skipped when the image exists; DOCKER_TEST_REBUILD_BASE=1 forces it);
#   3. build the Dockerfile on that base (--build-arg BASE_IMAGE=...), host network for pip;
#   4. check the image's configuration (non-root user, ENTRYPOINT, default CMD and its config);
#   5. run the demo inside the container; check its exit code and its JSON report's numbers.
# Each step prints its wall-clock time.
set -euo pipefail

cd "$(dirname "$0")/.."

SUITE=${DOCKER_TEST_SUITE:-bookworm}
MIRROR=${DOCKER_TEST_MIRROR:-http://deb.debian.org/debian}
BASE_IMAGE=${DOCKER_TEST_BASE:-localhost/companion-base:$SUITE}
IMAGE=${DOCKER_TEST_IMAGE:-localhost/companion:test}
WORK=${DOCKER_TEST_WORK:-build/docker-test}

step_start=0
step() {
    step_start=$(date +%s)
    echo "== docker-test: $*"
}
done_step() {
    echo "   done in $(($(date +%s) - step_start)) s"
}
fail() {
    echo "docker-test: FAIL: $*" >&2
    exit 1
}

mkdir -p "$WORK"

step "tools (podman, runc, mmdebstrap)"
missing=()
for tool in podman runc mmdebstrap; do
    command -v "$tool" >/dev/null || missing+=("$tool")
done
if ((${#missing[@]})); then
    [[ $(id -u) -eq 0 ]] || fail "need root to apt-get install ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
podman --version
done_step

# On these machines podman's default runtime (crun) and its default ulimits do not work.
export CONTAINERS_CONF="$PWD/$WORK/containers.conf"
cat >"$CONTAINERS_CONF" <<'CONF'
[containers]
default_ulimits = ["nofile=1024:1024", "nproc=1024:1024"]

[engine]
runtime = "runc"
CONF

step "base image $BASE_IMAGE"
if podman image exists "$BASE_IMAGE" && [[ -z ${DOCKER_TEST_REBUILD_BASE:-} ]]; then
    echo "   cached"
else
    # minbase: apt, dpkg, passwd (useradd) and libc; python3-venv brings ensurepip, which
    # the Dockerfile's build stage uses to make its venv.
    mmdebstrap --variant=minbase --include=python3,python3-venv --format=tar \
        "$SUITE" "$WORK/base.tar" "$MIRROR"
    podman import --change 'CMD ["/usr/bin/python3"]' "$WORK/base.tar" "$BASE_IMAGE"
    rm -f "$WORK/base.tar"
fi
podman run --rm "$BASE_IMAGE" python3 --version
done_step

step "build $IMAGE from Dockerfile"
# Where a TLS-intercepting proxy stands between pip and PyPI, the host trusts a CA that the
# base image does not: lend the host's bundle to pip for the build's RUN steps only (a
# build volume is not committed, so nothing of it stays in the image).
host_ca=${PIP_CERT:-${SSL_CERT_FILE:-/etc/ssl/certs/ca-certificates.crt}}
build_opts=()
if [[ -f $host_ca ]]; then
    printf '[global]\ncert = /etc/ssl/certs/host-ca.crt\n' >"$WORK/pip.conf"
    build_opts+=(-v "$(realpath "$host_ca"):/etc/ssl/certs/host-ca.crt:ro"
        -v "$PWD/$WORK/pip.conf:/etc/pip.conf:ro")
fi
old_id=$(podman image inspect --format '{{.Id}}' "$IMAGE" 2>/dev/null || true)
# --layers=false: no per-instruction cache images; each run would leave ~700 MB of them.
podman build --layers=false --network host "${build_opts[@]}" --build-arg "BASE_IMAGE=$BASE_IMAGE" \
    -t "$IMAGE" -f Dockerfile .
# The previous test image lost its tag to the new one: remove it (still in use: leave it).
if [[ -n $old_id && $old_id != "$(podman image inspect --format '{{.Id}}' "$IMAGE")" ]]; then
    podman rmi "$old_id" >/dev/null 2>&1 || true
fi
done_step

step "image configuration"
config=$(podman image inspect --format '{{json .Config}}' "$IMAGE")
python3 - "$config" <<'PY'
import json
import sys

config = json.loads(sys.argv[1])
problems = []
if config.get("User") in (None, "", "root", "0"):
    problems.append(f"runs as root (User={config.get('User')!r})")
if config.get("Entrypoint") != ["companion"]:
    problems.append(f"ENTRYPOINT is {config.get('Entrypoint')!r}, not ['companion']")
cmd = config.get("Cmd") or []
if cmd[:3] != ["run", "--connect", "udpin://0.0.0.0:14540"]:
    problems.append(f"default CMD is {cmd!r}")
if problems:
    sys.exit("docker-test: FAIL: " + "; ".join(problems))
print(f"   user {config['User']}, entrypoint {config['Entrypoint']}, cmd {cmd}")
PY
uid=$(podman run --rm --entrypoint id "$IMAGE" -u)
[[ $uid != 0 ]] || fail "the container runs as uid 0"
podman run --rm "$IMAGE" --help >/dev/null || fail "companion --help failed in the container"
# The default CMD's config must load inside the image (a bad one would exit 2 at start).
podman run --rm --network none --entrypoint /opt/venv/bin/python "$IMAGE" -c \
    "from companion.config import load_config; load_config('/etc/companion/px4-sitl.toml')" ||
    fail "the default CMD's config does not load in the container"
done_step

step "demo inside the container"
# --network none: the demo's plant and tracker talk over the container's own loopback. The
# demo runs in lockstep by default (the plant steps on each setpoint): load cannot change it.
set +e
podman run --rm --network none "$IMAGE" demo >"$WORK/report.json" 2>"$WORK/demo.log"
rc=$?
set -e
tail -n 3 "$WORK/demo.log"
[[ $rc -eq 0 ]] || { cat "$WORK/demo.log" >&2; fail "demo exited with $rc (report: $WORK/report.json)"; }
python3 scripts/check_demo_report.py "$WORK/report.json" || fail "the demo's report breaks the bounds"
done_step

echo "docker-test: OK ($IMAGE on $BASE_IMAGE)"
