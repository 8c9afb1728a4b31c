# `docker compose up --build`: the service on http://localhost:8000 with its job store in a named volume
services:
  nemf:
    build: .
    image: nemf:latest
    ports:
      - "8000:8000"
    volumes:
      - nemf-data:/data
    environment:
      NEMF_WORKERS: "2"
      NEMF_QUEUE_LIMIT: "32"
      NEMF_MAX_ITERATIONS: "2000"
      NEMF_JOB_TIMEOUT_S: "600"
      NEMF_LOG_LEVEL: "INFO"
      # NEMF_API_KEY: "change-me"         # guards everything but /health/*
      # NEMF_CORS_ORIGINS: "http://localhost:3000"
      # NEMF_CHECKPOINT: /data/model.safetensors   # default: the bundled model
    restart: unless-stopped

volumes:
  nemf-data:
