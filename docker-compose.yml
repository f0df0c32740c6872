# PostgreSQL plus the app. Set STRIDELAB_SECRET_KEY (>= 32 characters) and POSTGRES_PASSWORD in
# a .env file beside this one; stimulus sets go in the `media` volume (/data/stimuli).
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_DB: stridelab
      POSTGRES_USER: stridelab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U stridelab -d stridelab"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  app:
    build: .
    depends_on:
      db:
        condition: service_healthy
    environment:
      STRIDELAB_ENV: production
      STRIDELAB_DATABASE_URL: postgresql+psycopg://stridelab:${POSTGRES_PASSWORD}@db:5432/stridelab
      STRIDELAB_SECRET_KEY: ${STRIDELAB_SECRET_KEY:?set STRIDELAB_SECRET_KEY in .env}
      STRIDELAB_BASE_URL: ${STRIDELAB_BASE_URL:-http://localhost:8000}
      STRIDELAB_MEDIA_DIR: /data/stimuli
      STRIDELAB_DB_POOL_SIZE: "10"
      STRIDELAB_DB_MAX_OVERFLOW: "0"
    command: ["sh", "-c", "stridelab db upgrade && stridelab serve --host 0.0.0.0 --port 8000 --workers 2"]
    ports:
      - "8000:8000"
    volumes:
      - media:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

volumes:
  pgdata:
  media:
