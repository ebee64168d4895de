# The dse service: `docker build -t dse .` then
#   docker run -p 8000:8000 -v dse-data:/data dse
# The install steps are the README's (a virtual environment and an editable install,
# which keeps the Alembic revisions in migrations/ beside the package), without the
# dev extras.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN useradd --create-home --uid 10001 dse

WORKDIR /app
# Dependencies first, so that a change to the code does not reinstall them.
COPY pyproject.toml README.md* ./
COPY dse_engine dse_engine
COPY dse_cli dse_cli
COPY service service
COPY migrations migrations
COPY alembic.ini ./
RUN python -m venv .venv \
    && .venv/bin/pip install --quiet --upgrade pip \
    && .venv/bin/pip install --quiet -e .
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
