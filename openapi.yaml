openapi: 3.1.0
info:
  title: linesplat service
  version: 1.0.0
  summary: Raster line art in, fitted cubic Bézier strokes out, as asynchronous jobs.
  description: |
    Submit a drawing as a job (`POST /v1/jobs`), follow it (`GET /v1/jobs/{id}` or the
    Server-Sent Events of `GET /v1/jobs/{id}/events`), then fetch the result as SVG, JSON
    (linesplat drawing format v1) or the brush-texture PNG.

    Every error is `application/problem+json` (RFC 9457) with a stable `code`; the codes are
    listed in the `Problem` schema. 429 and 503 answers carry `Retry-After` (seconds). Any
    request whose headers exceed 16 KiB in all is answered 431 `headers_too_large`. A
    connection opened while the server holds its most connections is answered 503
    `too_many_connections` and closed; one that takes longer than the header timeout to send
    its headers is closed. An upload whose body pauses longer than the body timeout is
    answered 408 `body_timeout`.

    Authentication: while the server has no API keys, requests need none (a local
    single-user run). Once keys exist (`linesplat keys add`), every `/v1/` request needs
    `Authorization: Bearer TOKEN` (401 `unauthorized` otherwise); each job belongs to the key
    that submitted it and other keys get 404 for it, exactly as for a missing job; listings
    show only the caller's jobs. Submissions are rate-limited per key (429 `rate_limited`)
    and held to the key's quota of queued + running jobs (429 `quota_exceeded`).

    Webhooks: a job may name `options.webhook_url` (a host on the server's allow-list); when
    it ends, the job resource is POSTed there, signed with the Standard Webhooks headers and
    retried with backoff. The job's `webhook` field shows the delivery (see the `Webhook`
    schema).
  license:
    name: MIT OR Apache-2.0
    identifier: MIT OR Apache-2.0
servers:
  - url: http://127.0.0.1:8080
security:
  - {}
  - apiKey: []
tags:
  - name: jobs
  - name: operations
paths:
  /v1/jobs:
    post:
      tags: [jobs]
      operationId: createJob
      summary: Submit a drawing for vectorization.
      description: |
        The job is committed to the queue before `202` is sent. With `Prefer: wait=N`
        (N ≤ 60 s, capped by the server's configured maximum) the answer waits up to N seconds
        and is `200` with the finished job when it ends in time (`Preference-Applied` says
        so). The same `Idempotency-Key` with the same parts returns the same job
        (`Idempotent-Replayed: true`); with other parts it is refused with `422`.

        A resume job names a finished job in `options.init.job` (its result is the start
        drawing; the `file` part may then be left out and the job's image is reused), or
        carries an edited drawing in `options.init.drawing` (JSON v1) or in the `init` part
        (JSON v1 or an SVG that linesplat wrote).

        A clip job (`kind: clip`) is one video (MP4, WebM, MOV; the server needs FFmpeg, 415
        otherwise), one animated GIF, APNG or WebP of more than one frame, or several `file`
        parts (still images of one size, in order). Its frames are checked at submission
        against the server's limits (`--max-clip-frames`, `--max-clip-pixels`,
        `--max-clip-seconds` and the per-frame pixel limits: 413 `clip_too_large`; 422
        `clip_undecodable`). It is fitted as one set of strokes with stable ids that moves
        through the clip, and stores `clip` (linesplat-clip JSON v1) and `svg` (an animated
        SVG); each frame's drawing is served by `GET .../result?format=json&frame=N`. Clip jobs
        take no `init`, `freeze` or `frozen_strokes`.
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          schema: {type: string, minLength: 1, maxLength: 255}
        - name: Prefer
          in: header
          required: false
          description: "`wait=N`: wait up to N seconds for the job to end."
          schema: {type: string, examples: ["wait=10"]}
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              additionalProperties: false
              properties:
                file:
                  type: array
                  items:
                    type: string
                    contentMediaType: application/octet-stream
                  description: |
                    The drawing (PNG, JPEG, WebP, BMP, TIFF or GIF; sniffed from the bytes, 415
                    otherwise; 422 when it does not decode). Needed unless `options.init.job`
                    names the job whose image to reuse. A clip: one video or animated image,
                    or several parts, one still image each, in order.
                options:
                  $ref: '#/components/schemas/SubmitOptions'
                init:
                  type: string
                  contentMediaType: application/octet-stream
                  description: A start drawing as linesplat JSON v1 or an SVG that linesplat wrote.
            encoding:
              options:
                contentType: application/json
      responses:
        '200':
          description: "The job ended within the `Prefer: wait` time."
          headers:
            Location: {$ref: '#/components/headers/Location'}
            Preference-Applied: {schema: {type: string}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
          links:
            GetJob: {operationId: getJob, parameters: {id: '$response.body#/id'}, description: The job.}
            JobEvents: {operationId: jobEvents, parameters: {id: '$response.body#/id'}, description: Its events.}
            JobResult: {operationId: jobResult, parameters: {id: '$response.body#/id'}, description: Its result, once it has succeeded.}
            JobInput: {operationId: jobInput, parameters: {id: '$response.body#/id'}, description: Its input image.}
            CancelJob: {operationId: cancelJob, parameters: {id: '$response.body#/id'}, description: Cancel it.}
            DeleteJob: {operationId: deleteJob, parameters: {id: '$response.body#/id'}, description: Remove it.}
        '202':
          description: The job is queued (or running); follow `Location`.
          headers:
            Location: {$ref: '#/components/headers/Location'}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
          links:
            GetJob: {operationId: getJob, parameters: {id: '$response.body#/id'}, description: The job.}
            JobEvents: {operationId: jobEvents, parameters: {id: '$response.body#/id'}, description: Its events.}
            JobResult: {operationId: jobResult, parameters: {id: '$response.body#/id'}, description: Its result, once it has succeeded.}
            JobInput: {operationId: jobInput, parameters: {id: '$response.body#/id'}, description: Its input image.}
            CancelJob: {operationId: cancelJob, parameters: {id: '$response.body#/id'}, description: Cancel it.}
            DeleteJob: {operationId: deleteJob, parameters: {id: '$response.body#/id'}, description: Remove it.}
        '400': {$ref: '#/components/responses/Problem'}
        '408': {$ref: '#/components/responses/Problem'}
        '413': {$ref: '#/components/responses/Problem'}
        '415': {$ref: '#/components/responses/Problem'}
        '422': {$ref: '#/components/responses/Problem'}
        '429': {$ref: '#/components/responses/RetryProblem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
        '507': {$ref: '#/components/responses/RetryProblem'}
    get:
      tags: [jobs]
      operationId: listJobs
      summary: List jobs, newest first, a page at a time.
      parameters:
        - name: status
          in: query
          schema: {$ref: '#/components/schemas/JobStatus'}
        - name: limit
          in: query
          schema: {type: integer, minimum: 1, maximum: 200, default: 50}
        - name: cursor
          in: query
          description: The `next_cursor` of the previous page (a job id).
          schema: {type: string, format: uuid}
      responses:
        '200':
          description: A page of jobs. `Link` with `rel="next"` names the next page.
          headers:
            Link: {schema: {type: string}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobList'}
        '400': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /v1/jobs/{id}:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: getJob
      summary: A job's state, options, progress, metrics and result links.
      responses:
        '200':
          description: The job.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '404': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
    delete:
      tags: [jobs]
      operationId: deleteJob
      summary: Cancel the job if it runs and remove it with everything stored for it.
      responses:
        '204':
          description: Removed.
        '404': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /v1/jobs/{id}/events:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: jobEvents
      summary: The job's events as Server-Sent Events.
      description: |
        Events: `status` (each state change), `progress` (throttled, at most about 10 a
        second), `preview` (the drawing as SVG: the start drawing of a resume job,
        the drawing after the initialisation, then every 10 iterations at most twice a second,
        and the final drawing), `error` (before `done` of a failed
        job) and `done` (last; the stream then ends). Each event's `id` is its sequence
        number in the job's persisted log; reconnecting with `Last-Event-ID` replays exactly
        the events after it. Comments are sent as keep-alives while the job is idle. The data
        of each event is JSON: see `StatusEvent`, `ProgressEvent`, `PreviewEvent`,
        `ErrorEvent` and `DoneEvent`.
      parameters:
        - name: Last-Event-ID
          in: header
          required: false
          schema: {type: string, pattern: '^[0-9]{1,18}$', description: 'the id of the last event seen (event ids stay far below 10^18)'}
      responses:
        '200':
          description: The event stream. Its schema describes each event (as OpenAPI 3.2's `itemSchema` does).
          content:
            text/event-stream:
              schema:
                type: object
                required: [event, id, data]
                properties:
                  event: {type: string, enum: [status, progress, preview, error, done]}
                  id: {type: string, pattern: '^[0-9]+$'}
                  data: {type: string, contentMediaType: application/json}
        '400': {$ref: '#/components/responses/Problem'}
        '404': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /v1/jobs/{id}/result:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: jobResult
      summary: The result, by `?format=` or by `Accept`.
      description: |
        `format=svg` (`image/svg+xml`, the default for `*/*`), `format=json`
        (`application/json`, drawing format v1) or `format=brush` (`image/png`, the texture
        atlas; stored only for drawings with textured strokes).

        A clip job: `format=clip` (`application/json`, linesplat-clip v1, also for
        `Accept: application/json`), `format=svg` (the animated SVG), and one frame's drawing
        with `frame=N`: `format=json` (the default) or `format=svg`; strokes hidden in that
        frame are left out and ids are the clip's. `frame` on an image job or past the
        clip's last frame, `format=json` of a clip without `frame`, and a format a job did
        not store are 404 `result_not_stored`.
      parameters:
        - name: format
          in: query
          schema: {type: string, enum: [svg, json, brush, clip]}
        - name: frame
          in: query
          description: A clip job's frame, from 0.
          schema: {type: integer, minimum: 0, maximum: 4294967295}
      responses:
        '200':
          description: The result file.
          content:
            image/svg+xml:
              schema: {type: string}
            application/json:
              schema: {type: object}
            image/png:
              schema: {type: string, contentMediaType: image/png}
        '400': {$ref: '#/components/responses/Problem'}
        '404': {$ref: '#/components/responses/Problem'}
        '406': {$ref: '#/components/responses/Problem'}
        '409': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /v1/jobs/{id}/input:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: jobInput
      summary: The image the job was given.
      description: |
        The uploaded image as stored, in its own format (`input.format` of the job), in any
        state of the job: a client that edits a result resumes with it as the `file` part.
        A clip of several `file` parts: `part=K` is the K-th (from 0; its own format, sniffed).
      parameters:
        - name: part
          in: query
          description: A clip's part, from 0 (default 0); 404 past its last.
          schema: {type: integer, minimum: 0, maximum: 4294967295}
      responses:
        '200':
          description: The uploaded image.
          content:
            image/png:
              schema: {type: string, contentMediaType: image/png}
            image/jpeg:
              schema: {type: string, contentMediaType: image/jpeg}
            image/webp:
              schema: {type: string, contentMediaType: image/webp}
            image/bmp:
              schema: {type: string, contentMediaType: image/bmp}
            image/tiff:
              schema: {type: string, contentMediaType: image/tiff}
            image/gif:
              schema: {type: string, contentMediaType: image/gif}
            video/mp4:
              schema: {type: string, contentMediaType: video/mp4}
            video/webm:
              schema: {type: string, contentMediaType: video/webm}
            video/quicktime:
              schema: {type: string, contentMediaType: video/quicktime}
        '400': {$ref: '#/components/responses/Problem'}
        '404': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /v1/jobs/{id}/cancel:
    parameters:
      - $ref: '#/components/parameters/JobId'
    post:
      tags: [jobs]
      operationId: cancelJob
      summary: Cancel a job.
      description: |
        A queued job is canceled at once (`200`). A running job is asked to stop (`202`); its
        fit stops within one iteration and the job ends `canceled`. Canceling a canceled job
        is `200`; a job that succeeded or failed is `409`.
      responses:
        '200':
          description: The job is canceled.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '202':
          description: Cancellation requested; the job ends shortly.
          headers:
            Location: {$ref: '#/components/headers/Location'}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '404': {$ref: '#/components/responses/Problem'}
        '409': {$ref: '#/components/responses/Problem'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      summary: Liveness.
      responses:
        '200':
          description: The process serves requests.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Health'}
  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      summary: Readiness (database and blob store answer, not shutting down).
      responses:
        '200':
          description: Ready.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Ready'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus metrics (text format 0.0.4).
      description: |
        `linesplat_jobs{state}`, `linesplat_queue_depth`, `linesplat_workers`,
        `linesplat_workers_busy`, histograms `linesplat_job_duration_seconds`,
        `linesplat_job_queue_wait_seconds`, `linesplat_iteration_duration_seconds`,
        `linesplat_http_request_duration_seconds`, and counters
        `linesplat_jobs_submitted_total`, `linesplat_jobs_finished_total{status}`,
        `linesplat_http_responses_total{class}`.
      responses:
        '200':
          description: The metrics.
          content:
            text/plain:
              schema: {type: string}
        '500': {$ref: '#/components/responses/Problem'}
        '503': {$ref: '#/components/responses/RetryProblem'}
  /openapi.yaml:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document.
      responses:
        '200':
          description: OpenAPI 3.1 in YAML.
          content:
            application/yaml:
              schema: {type: object, description: "The document (a YAML mapping, as clients parse it)."}
components:
  securitySchemes:
    apiKey:
      type: http
      scheme: bearer
      description: An API key made by `linesplat keys add` (`ls_ID_SECRET`).
  parameters:
    JobId:
      name: id
      in: path
      required: true
      schema: {type: string, format: uuid}
  headers:
    Location:
      description: The job's URL.
      schema: {type: string}
    Retry-After:
      description: Seconds to wait before trying again.
      schema: {type: integer, minimum: 1}
  responses:
    Problem:
      description: A problem (RFC 9457).
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    Unauthorized:
      description: API keys exist and the request has no valid one (RFC 9457 problem).
      headers:
        WWW-Authenticate: {schema: {type: string}}
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    RetryProblem:
      description: A problem (RFC 9457); try again after `Retry-After` seconds.
      headers:
        Retry-After: {$ref: '#/components/headers/Retry-After'}
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
  schemas:
    JobStatus:
      type: string
      enum: [queued, running, succeeded, failed, canceled]
    Problem:
      type: object
      additionalProperties: false
      required: [type, title, status, detail, code]
      properties:
        type: {type: string, pattern: '^urn:linesplat:problem:[a-z_]+$'}
        title: {type: string}
        status: {type: integer, minimum: 400, maximum: 599}
        detail: {type: string}
        code:
          type: string
          enum:
            - bad_request
            - malformed_multipart
            - options_not_json
            - invalid_query
            - invalid_idempotency_key
            - not_found
            - job_not_found
            - result_not_stored
            - method_not_allowed
            - not_acceptable
            - job_not_succeeded
            - job_already_finished
            - payload_too_large
            - image_too_large
            - headers_too_large
            - body_timeout
            - unsupported_media_type
            - unsupported_image_format
            - missing_file
            - empty_file
            - unknown_part
            - image_undecodable
            - clip_too_large
            - clip_undecodable
            - invalid_options
            - invalid_init
            - invalid_webhook_url
            - webhook_host_not_allowed
            - webhooks_disabled
            - limit_exceeded
            - idempotency_key_reused
            - rate_limited
            - quota_exceeded
            - unauthorized
            - queue_full
            - shutting_down
            - not_ready
            - too_many_connections
            - insufficient_storage
            - database_unavailable
            - internal_error
    SubmitOptions:
      type: object
      additionalProperties: false
      dependentRequired: {frozen_strokes: [init]}
      description: The `options` part. Every field is optional.
      properties:
        mode: {type: string, enum: [auto, clean, textured], default: auto}
        iterations:
          type: integer
          minimum: 0
          maximum: 2000
          description: >-
            Iteration cap per fitting stage (0 runs the initialisation alone); at most the
            server's limit (`--max-iterations`, 2000 by default: the maximum here), 422 past it.
        relayout_every:
          type: integer
          minimum: 1
          maximum: 4294967295
          default: 1
          description: >-
            Iterations each stroke keeps its sample layout (as the CLI's --relayout-every):
            4 halves the CPU's share of a GPU iteration at about 0.2 dB of PSNR.
        width_degree:
          type: integer
          minimum: 0
          maximum: 8
          default: 5
          description: >-
            Highest degree of the width polynomial along each stroke on clean input (as the CLI's
            --width-degree); each stroke keeps the lowest degree its ink needs, a constant width
            where it does not change. 0 fits one width per stroke.
        full_resolution:
          type: boolean
          default: false
          description: >-
            Fit a drawing over 1024 × 1024 px at its own resolution (as the CLI's
            --full-resolution). By default it is halved (while its thin strokes stay 2 px wide),
            fitted there and refined at its own resolution: faster on scans, the same strokes at
            any dpi.
        time_limit:
          type: number
          exclusiveMinimum: 0
          maximum: 600
          description: >-
            Seconds of fitting at most; default and cap are the server's per-job limit
            (`--max-job-seconds`, 600 by default: the maximum here), 422 past it.
        seed:
          type: integer
          minimum: 0
          maximum: 18446744073709551615
          description: Seed of the fit's random choices; chosen by the server (below 2^53) when absent.
        freeze:
          description: Parameter groups held fixed for every stroke.
          oneOf:
            - type: string
              pattern: '^\s*((points|width|texture)\s*(,\s*(points|width|texture)\s*)*)?$'
            - type: array
              items: {type: string, enum: [points, width, texture]}
        frozen_strokes:
          type: array
          items: {type: integer, minimum: 0, maximum: 18446744073709551615}
          description: Ids of strokes of the start drawing held entirely fixed (needs init).
        init:
          type: object
          additionalProperties: false
          minProperties: 1
          maxProperties: 1
          description: Exactly one of `job` (a succeeded job to resume from) or `drawing` (JSON v1).
          properties:
            job: {type: string, format: uuid}
            drawing: {type: object}
        outputs:
          type: array
          items: {type: string, enum: [svg, json, brush, clip]}
          minItems: 1
          contains: {enum: [svg, json, clip]}
          description: >-
            Result formats to store. An image job: svg, json, brush (default all; needs svg or
            json, a drawing to resume from). A clip job: clip and svg (default both; needs clip).
        fps:
          type: number
          exclusiveMinimum: 0
          maximum: 1000
          description: >-
            A clip job's frame rate, over the file's own (still-image parts have none; the
            animated SVG then plays at 12). 422 on an image job.
        webhook_url:
          type: string
          maxLength: 2048
          format: uri
          description: |
            When the job ends (succeeded, failed or canceled) the job resource is POSTed here,
            signed with Standard Webhooks headers (see `Webhook`). Plain `http` only (`https`
            too where the server is built with the `webhooks-https` feature); the host
            must be on the server's webhook allow-list (422 `webhook_host_not_allowed`
            otherwise, `invalid_webhook_url` for a URL that is not http, and
            `webhooks_disabled` when the server has no allow-list).
    ResolvedOptions:
      type: object
      additionalProperties: false
      required: [mode, iterations, time_limit, seed, freeze, frozen_strokes, relayout_every, width_degree, init, outputs]
      properties:
        mode: {type: string, enum: [auto, clean, textured]}
        iterations: {type: [integer, 'null'], minimum: 0}
        time_limit: {type: number, exclusiveMinimum: 0}
        seed: {type: integer, minimum: 0}
        freeze:
          type: array
          items: {type: string, enum: [points, width, texture]}
        frozen_strokes:
          type: array
          items: {type: integer, minimum: 0}
        relayout_every: {type: integer, minimum: 1}
        width_degree: {type: integer, minimum: 0, maximum: 8}
        full_resolution: {type: boolean}
        init:
          anyOf:
            - type: 'null'
            - type: object
              additionalProperties: false
              required: [source, job, strokes]
              properties:
                source: {type: string, enum: [job, drawing]}
                job: {type: [string, 'null'], format: uuid}
                strokes: {type: integer, minimum: 0}
        outputs:
          type: array
          minItems: 1
          items: {type: string, enum: [svg, json, brush, clip]}
        fps: {type: number, exclusiveMinimum: 0, description: "A clip job's `fps` option, when given."}
    Progress:
      type: object
      additionalProperties: false
      required: [stage, iteration, iterations, loss, strokes, elapsed]
      properties:
        stage: {type: string, enum: [waiting, init, coarse, geometry, texture, refine], description: "waiting: the job waits for memory held by running jobs (--fit-memory-mb), nothing is fitted yet; refine: a large drawing fitted at a working resolution, refined at its own"}
        iteration: {type: integer, minimum: 0}
        iterations: {type: integer, minimum: 0}
        loss: {type: [number, 'null'], minimum: 0}
        strokes: {type: integer, minimum: 0}
        elapsed: {type: number, minimum: 0, description: Seconds since the job's run started.}
    ClipProgress:
      type: object
      additionalProperties: false
      required: [stage, frame, frames, iteration, iterations, keyframes, strokes, worst_psnr, elapsed]
      description: A clip job's progress, at each frame; `iteration` and `iterations` count frames.
      properties:
        stage: {type: string, enum: [keyframe, track], description: "`keyframe`: vectorizing a reference frame; `track`: carrying the strokes onto a frame and fitting them."}
        frame: {type: integer, minimum: 0}
        frames: {type: integer, minimum: 1}
        iteration: {type: integer, minimum: 0}
        iterations: {type: integer, minimum: 1}
        keyframes: {type: integer, minimum: 0}
        strokes: {type: integer, minimum: 0}
        worst_psnr: {type: [number, 'null'], description: Lowest PSNR of the frames fitted so far, dB.}
        elapsed: {type: number, minimum: 0, description: Seconds since the job's run started.}
    ClipMetrics:
      type: object
      additionalProperties: false
      required: [kind, mode, frames, fps, strokes, keyframes, psnr, worst_psnr, frame_psnr, stopped, seconds, queue_seconds, attempt]
      properties:
        kind: {const: clip}
        mode: {type: string, enum: [clean, textured]}
        frames: {type: integer, minimum: 1}
        fps: {type: [number, 'null']}
        strokes: {type: integer, minimum: 0, description: Strokes of the clip (over all its frames).}
        keyframes:
          type: array
          items: {type: integer, minimum: 0}
          description: Frames vectorized as references, in order (the first is frame 0).
        psnr: {type: [number, 'null'], description: Mean PSNR of the frames' drawings against them, dB.}
        worst_psnr: {type: [number, 'null']}
        frame_psnr:
          type: array
          items: {type: [number, 'null']}
        stopped: {type: string, enum: [done, time_limit, canceled], description: "`time_limit`: the later frames were carried by the tracker alone."}
        seconds: {type: number, minimum: 0}
        queue_seconds: {type: number, minimum: 0}
        attempt: {type: integer, minimum: 1}
        renderer: {type: string}
    Metrics:
      type: object
      additionalProperties: false
      required: [mode, strokes, psnr, iterations, initial_loss, loss, pruned, added, removed_points, stopped, fit_seconds, seconds, queue_seconds, attempt, init]
      properties:
        mode: {type: string, enum: [clean, textured]}
        strokes: {type: integer, minimum: 0}
        psnr: {type: [number, 'null'], description: PSNR of the result's rendering against the input, dB.}
        iterations:
          type: object
          additionalProperties: false
          required: [geometry, texture]
          properties:
            geometry: {type: integer, minimum: 0}
            texture: {type: integer, minimum: 0}
        initial_loss: {type: [number, 'null']}
        loss: {type: [number, 'null']}
        pruned: {type: integer, minimum: 0}
        added: {type: integer, minimum: 0}
        removed_points: {type: integer, minimum: 0}
        stopped: {type: string, enum: [done, time_limit, canceled]}
        fit_seconds: {type: number, minimum: 0}
        seconds: {type: number, minimum: 0}
        queue_seconds: {type: number, minimum: 0}
        attempt: {type: integer, minimum: 1}
        renderer: {type: string, description: "The backend that ran the fit (`cpu`, `gpu`; see `--backend`)."}
        init:
          anyOf:
            - type: 'null'
            - type: object
              additionalProperties: false
              required: [strokes, textured, ink, paper, typical_width, cues]
              properties:
                strokes: {type: integer, minimum: 0}
                textured: {type: boolean}
                ink: {type: [number, 'null']}
                paper: {type: [number, 'null']}
                typical_width: {type: [number, 'null']}
                cues:
                  type: array
                  items: {type: string}
    JobError:
      type: object
      additionalProperties: false
      required: [code, detail]
      properties:
        code:
          type: string
          description: |
            `attempts_exhausted`, `vectorize_failed`, `image_undecodable`, `clip_undecodable`, `input_missing`,
            `invalid_init`, `export_failed`, `storage_failed` (the results could not be
            written, e.g. a full disk) or `internal_error`.
        detail: {type: string}
    Webhook:
      type: object
      additionalProperties: false
      required: [url, status, attempts, last_error, next_attempt_at, delivered_at]
      description: |
        The delivery of the job's webhook. When the job ends the job resource (this schema's
        parent, as `GET /v1/jobs/{id}` returns it at the time of the try) is POSTed to `url`
        with `Content-Type: application/json` and the Standard Webhooks headers:
        `webhook-id` (`job_<id>_<status>`, the same on every try), `webhook-timestamp` (Unix
        seconds) and `webhook-signature` (`v1,` and the base64 HMAC-SHA256 of
        `{webhook-id}.{webhook-timestamp}.{body}` keyed with the base64-decoded part of the
        server's `whsec_` secret). Any 2xx answer delivers it; other answers, timeouts and
        connection errors are retried with exponential backoff up to the server's number of
        attempts. Redirects are not followed. Deliveries are queued in the database when the
        job ends, so they survive restarts, and any node may make them.
      properties:
        url: {type: string}
        status:
          type: string
          enum: [waiting, pending, delivered, failed]
          description: "`waiting`: the job has not ended; `pending`: a try is due or in flight; `delivered`; `failed`: no try left."
        attempts: {type: integer, minimum: 0, description: Tries so far.}
        last_error: {type: [string, 'null'], description: Why the last failed try failed.}
        next_attempt_at: {type: [string, 'null'], format: date-time, description: "When the next try is due (pending only)."}
        delivered_at: {type: [string, 'null'], format: date-time}
    Job:
      type: object
      additionalProperties: false
      required: [id, kind, status, created_at, started_at, finished_at, expires_at, attempts, max_attempts, cancel_requested, input, options, progress, metrics, error, webhook, links]
      properties:
        id: {type: string, format: uuid}
        kind: {type: string, enum: [image, clip]}
        status: {$ref: '#/components/schemas/JobStatus'}
        created_at: {type: string, format: date-time}
        started_at: {type: [string, 'null'], format: date-time}
        finished_at: {type: [string, 'null'], format: date-time}
        expires_at:
          type: [string, 'null']
          format: date-time
          description: When the finished job and its results are removed.
        attempts: {type: integer, minimum: 0}
        max_attempts: {type: integer, minimum: 1}
        cancel_requested: {type: boolean}
        input:
          type: object
          additionalProperties: false
          required: [format, bytes, width, height]
          properties:
            format: {type: string, enum: [png, jpeg, webp, bmp, tiff, gif, mp4, webm, mov], description: "The (first) part's format."}
            bytes: {type: integer, minimum: 1, description: All parts together.}
            width: {type: integer, minimum: 1}
            height: {type: integer, minimum: 1}
            frames: {type: integer, minimum: 1, description: A clip's frames.}
            fps: {type: [number, 'null'], description: "A clip's frame rate (the `fps` option, else the file's own)."}
            parts: {type: integer, minimum: 1, description: "A clip's `file` parts."}
            source: {type: string, enum: [animation, video, stills]}
        options: {$ref: '#/components/schemas/ResolvedOptions'}
        progress:
          anyOf:
            - type: 'null'
            - $ref: '#/components/schemas/Progress'
            - $ref: '#/components/schemas/ClipProgress'
        metrics:
          anyOf:
            - type: 'null'
            - $ref: '#/components/schemas/Metrics'
            - $ref: '#/components/schemas/ClipMetrics'
        error:
          anyOf:
            - type: 'null'
            - $ref: '#/components/schemas/JobError'
        webhook:
          anyOf:
            - type: 'null'
            - $ref: '#/components/schemas/Webhook'
        links:
          type: object
          additionalProperties: false
          required: [self, events, cancel, results]
          properties:
            self: {type: string}
            events: {type: string}
            cancel: {type: string}
            results:
              type: object
              additionalProperties: false
              properties:
                svg: {type: string}
                json: {type: string}
                brush: {type: string}
                clip: {type: string}
            frame:
              type: object
              additionalProperties: false
              required: [json, svg]
              description: "A succeeded clip job's frames: URL templates, `{n}` the frame from 0."
              properties:
                json: {type: string}
                svg: {type: string}
    JobList:
      type: object
      additionalProperties: false
      required: [jobs, next_cursor]
      properties:
        jobs:
          type: array
          items: {$ref: '#/components/schemas/Job'}
        next_cursor: {type: [string, 'null']}
    Health:
      type: object
      additionalProperties: false
      required: [status]
      properties:
        status: {const: ok}
    Ready:
      type: object
      additionalProperties: false
      required: [status, workers, busy, renderer, time]
      properties:
        status: {const: ready}
        workers: {type: integer, minimum: 1}
        busy: {type: integer, minimum: 0}
        renderer: {type: string}
        time: {type: string, format: date-time}
    StatusEvent:
      type: object
      additionalProperties: false
      required: [status]
      properties:
        status: {$ref: '#/components/schemas/JobStatus'}
        attempt: {type: integer, minimum: 0}
        reason: {type: string}
    ProgressEvent:
      anyOf:
        - $ref: '#/components/schemas/Progress'
        - $ref: '#/components/schemas/ClipProgress'
    PreviewEvent:
      type: object
      additionalProperties: false
      required: [stage, strokes, svg]
      properties:
        stage: {type: string, enum: [start, init, coarse, geometry, texture, refine, keyframe, final], description: "the fit stage the drawing comes from; start and final are the resume input and the result; keyframe is a clip's new reference drawing (its final is the first frame)"}
        strokes: {type: integer, minimum: 0}
        svg: {type: string}
    ErrorEvent:
      $ref: '#/components/schemas/JobError'
    DoneEvent:
      type: object
      additionalProperties: false
      required: [status, results]
      properties:
        status: {type: string, enum: [succeeded, failed, canceled]}
        results:
          type: object
          additionalProperties: false
          properties:
            svg: {type: string}
            json: {type: string}
            brush: {type: string}
            clip: {type: string}
