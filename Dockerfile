# The T3 service image: the API (`t3 serve`), workers (`t3 worker`) and migrations (`t3 migrate`).
# The dependencies come from requirements.lock (every package pinned with its hashes; regenerate it with the
# command at its top after changing pyproject.toml), then our wheel without its dependencies: the prompts,
# scenarios and migrations ship inside the wheel, so the image holds no checkout.
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY app ./app
COPY workers ./workers
RUN pip wheel --no-cache-dir --no-deps -w /dist .

FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    T3_DATA_DIR=/data
COPY requirements.lock /tmp/requirements.lock
RUN pip install --require-hashes -r /tmp/requirements.lock
COPY --from=build /dist/ /tmp/dist/
RUN pip install --no-deps /tmp/dist/*.whl \
    && rm -r /tmp/dist /tmp/requirements.lock \
    && useradd --system --create-home --uid 10001 t3 \
    && mkdir -p /data && chown t3 /data
USER t3
WORKDIR /home/t3
VOLUME ["/data"]
EXPOSE 8000 8080
CMD ["t3", "serve", "--host", "0.0.0.0", "--port", "8000"]
