FROM python:3.11-slim-bookworm

# Mesa's software EGL lets the precompute render inside the container (MUJOCO_GL=egl).
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /srv/stridelab
COPY pyproject.toml README.md ./
COPY app ./app
COPY simulation ./simulation
COPY static ./static
COPY migrations ./migrations
RUN pip install --no-cache-dir .

ENV MUJOCO_GL=egl \
    STRIDELAB_ENV=production \
    STRIDELAB_MEDIA_DIR=/data/stimuli \
    STRIDELAB_VAR_DIR=/data
EXPOSE 8000
CMD ["sh", "-c", "stridelab db upgrade && stridelab serve --host 0.0.0.0 --port 8000 --workers ${STRIDELAB_WORKERS:-2}"]
