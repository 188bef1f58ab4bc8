# MetaFollower service: CPU-only PyTorch, SQLite by default, the bundled artifact inside.
# The same image runs the API (CMD), `metafollower-service worker` and `migrate` (compose.yaml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    METAFOLLOWER_DATABASE_URL=sqlite:////data/metafollower.db \
    METAFOLLOWER_ARTIFACT_DIR=/data/artifacts \
    NUMBA_CACHE_DIR=/app/.numba-cache

WORKDIR /app
# CPU wheel index: the default PyPI torch wheel is a multi-GB CUDA build.
RUN pip install --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0"
COPY pyproject.toml README.md alembic.ini constraints.txt ./
COPY metafollower ./metafollower
COPY trainer ./trainer
COPY service ./service
COPY migrations ./migrations
RUN pip install -c constraints.txt -e ".[postgres,redis]" \
    && python -c "from metafollower.kernel import warm_up; warm_up()"

RUN useradd --system --uid 10001 --home-dir /app metafollower \
    && mkdir -p /data \
    && chown -R metafollower /data /app/.numba-cache
USER metafollower
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request, sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status == 200 else 1)"

CMD ["uvicorn", "service.main:app", "--host", "0.0.0.0", "--port", "8000", "--workers", "1"]
