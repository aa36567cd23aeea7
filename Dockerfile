# Terrex HTTP service, CPU only.
#   docker build -t terrex .
#   docker run --rm -p 8000:8000 -v terrex-data:/data terrex
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLCONFIGDIR=/tmp/matplotlib \
    NUMBA_CACHE_DIR=/home/terrex/.cache/numba

# The CPU build of torch goes in first: a bare `torch` requirement would pull a CUDA build.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

WORKDIR /opt/terrex
COPY pyproject.toml README.md ./
COPY costmodel ./costmodel
COPY planner ./planner
COPY app ./app
# The ray extra: `terrex serve --jobs ray:ADDRESS` and `terrex experiment --ray` (docs/scale-out.md).
RUN pip install ".[ray]" \
    && groupadd --gid 10001 terrex \
    && useradd --create-home --uid 10001 --gid 10001 terrex \
    && mkdir /data \
    && chown 10001:10001 /data

USER 10001:10001
# Compile the planner's numba kernels into the image so that a start does not pay for it.
RUN python -c "from planner import warm_up; warm_up()"

VOLUME ["/data"]
EXPOSE 8000
# Ready once the store answers and the demo models are trained (first start: up to ~2 min).
HEALTHCHECK --interval=15s --timeout=5s --start-period=180s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/v2/health/ready', timeout=4).status != 200)"]
CMD ["terrex", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
