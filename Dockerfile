# The dse service: `docker build -t dse .` then
#   docker run -p 8000:8000 -v dse-data:/data dse
# The install is the README's: exactly the versions locked in uv.lock, installed by the pinned uv into a
# virtual environment, the project itself editable (which keeps the Alembic revisions in migrations/ beside
# the package), without the dev extras.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    UV_PYTHON_DOWNLOADS=never \
    UV_PROJECT_ENVIRONMENT=/app/.venv \
    UV_LINK_MODE=copy \
    UV_NO_CACHE=1

RUN useradd --create-home --uid 10001 dse \
    && pip install --quiet uv==0.13.15

WORKDIR /app
# Dependencies first, so that a change to the code does not reinstall them.
COPY pyproject.toml uv.lock README.md* ./
RUN uv sync --locked --no-install-project --compile-bytecode
COPY dse_engine dse_engine
COPY dse_cli dse_cli
COPY service service
COPY migrations migrations
COPY alembic.ini ./
RUN uv sync --locked --compile-bytecode && .venv/bin/python -m compileall -q dse_engine dse_cli service
ENV PATH=/app/.venv/bin:$PATH

# The SQLite database (DSE_DATABASE_URL defaults to dse.db in the working directory)
# lives in a volume that the service user owns.
RUN mkdir /data && chown dse:dse /data
VOLUME /data
WORKDIR /data
USER dse

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4)"]
CMD ["dse", "serve", "--host", "0.0.0.0"]
