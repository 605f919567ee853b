# millstab: the API and the workers share this image (see docker-compose.yml, docs/service.md).
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1 \
    NUMBA_CACHE_DIR=/var/cache/millstab-numba MILLSTAB_DATA_DIR=/data
WORKDIR /src
COPY pyproject.toml README.md ./
COPY app ./app
COPY worker ./worker
COPY solver ./solver
RUN pip install . && python -m worker.warmup
RUN useradd --create-home millstab && mkdir -p /data && chown -R millstab /data /var/cache/millstab-numba
USER millstab
VOLUME /data
EXPOSE 8000
CMD ["millstab", "serve", "--host", "0.0.0.0", "--port", "8000"]
