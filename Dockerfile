# companion: MAVLink offboard target tracker (Xin & Fang 2011), as a container.
#
#   docker build -t companion .
#   docker run --rm --network host companion          # track against a PX4 SITL on the host
#   docker run --rm companion demo                    # the demo, inside the container
#
# BASE_IMAGE must be a Debian-like image with python3 (>= 3.11) and its venv module;
# scripts/docker-test.sh builds one with mmdebstrap where no registry image can be pulled.
ARG BASE_IMAGE=python:3.12-slim

# Build stage: a wheel of the project, installed with its dependencies into /opt/venv.
FROM ${BASE_IMAGE} AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY companion ./companion
COPY sim_bridge ./sim_bridge
COPY strict_toml ./strict_toml
# A venv (not the system pip) so the same steps work on python:3.12-slim and on Debian's
# python3, whose system pip refuses to install (PEP 668).
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/python -m pip wheel --no-cache-dir --no-deps --wheel-dir /wheels /src \
    && /opt/venv/bin/python -m pip install --no-cache-dir /wheels/companion_tracker-*.whl

# Runtime stage: the same base, the venv, the configs; no build tools, no sources.
FROM ${BASE_IMAGE} AS runtime
RUN useradd --create-home --home-dir /home/companion --uid 10001 --user-group \
        --shell /usr/sbin/nologin companion
COPY --from=build /opt/venv /opt/venv
COPY configs/ /etc/companion/
COPY scenarios/ /etc/companion/scenarios/
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    COMPANION_SCENARIOS=/etc/companion/scenarios \
    MPLBACKEND=Agg
# Numeric, so that hosts and Kubernetes' runAsNonRoot can check it is not root.
USER 10001:10001
# Output files (each run's flights/, the demo's out/) land here; mount a volume to keep them.
WORKDIR /home/companion
# PX4 SITL's offboard link sends to 14540.
EXPOSE 14540/udp
ENTRYPOINT ["companion"]
CMD ["run", "--connect", "udpin://0.0.0.0:14540", "--config", "/etc/companion/px4-sitl.toml"]
