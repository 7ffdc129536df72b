# flightapp runtime image: what the companion computer needs to fly, no torch, no simulator.
# The same install steps run in CI (`make docker-check`).
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /opt/flightapp
COPY pyproject.toml README.md ./
COPY flightapp ./flightapp
COPY sitl_stub ./sitl_stub
COPY configs ./configs
COPY models ./models
RUN python -m pip install --no-cache-dir . \
    && useradd --create-home --uid 10001 --groups dialout,video flightapp

USER 10001
# Relative paths in the configs (models/, configs/) resolve from here.
WORKDIR /opt/flightapp
ENTRYPOINT ["flightapp"]
CMD ["--help"]
