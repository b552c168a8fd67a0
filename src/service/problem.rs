//! Errors of the HTTP API as RFC 9457 problem details (`application/problem+json`), each with a
//! stable machine-readable `code`.
//!
//! [`Code`] is the catalogue: every code has one HTTP status and one title, and the strings are
//! part of the API contract (openapi.yaml lists them). A [`Problem`] adds the request-specific
//! `detail` and, for 429/503, a `Retry-After`. Internal failures are logged with their cause and
//! answered with a generic 500 that carries no internals (no stack traces, no paths).
//!
//! Limits: `type` is a URN (`urn:linesplat:problem:CODE`), not a dereferenceable page.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

/// Stable problem codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Code {
    BadRequest,
    MalformedMultipart,
    OptionsNotJson,
    InvalidQuery,
    InvalidIdempotencyKey,
    NotFound,
    JobNotFound,
    ResultNotStored,
    MethodNotAllowed,
    NotAcceptable,
    JobNotSucceeded,
    JobAlreadyFinished,
    PayloadTooLarge,
    ImageTooLarge,
    HeadersTooLarge,
    BodyTimeout,
    UnsupportedMediaType,
    UnsupportedImageFormat,
    MissingFile,
    EmptyFile,
    UnknownPart,
    ImageUndecodable,
    ClipTooLarge,
    ClipUndecodable,
    InvalidOptions,
    InvalidInit,
    InvalidWebhookUrl,
    WebhookHostNotAllowed,
    WebhooksDisabled,
    LimitExceeded,
    IdempotencyKeyReused,
    RateLimited,
    QuotaExceeded,
    Unauthorized,
    QueueFull,
    ShuttingDown,
    NotReady,
    TooManyConnections,
    InsufficientStorage,
    DatabaseUnavailable,
    Internal,
}

impl Code {
    /// Every code, for the catalogue test against openapi.yaml.
    pub const ALL: &'static [Code] = &[
        Code::BadRequest,
        Code::MalformedMultipart,
        Code::OptionsNotJson,
        Code::InvalidQuery,
        Code::InvalidIdempotencyKey,
        Code::NotFound,
        Code::JobNotFound,
        Code::ResultNotStored,
        Code::MethodNotAllowed,
        Code::NotAcceptable,
        Code::JobNotSucceeded,
        Code::JobAlreadyFinished,
        Code::PayloadTooLarge,
        Code::ImageTooLarge,
        Code::HeadersTooLarge,
        Code::BodyTimeout,
        Code::UnsupportedMediaType,
        Code::UnsupportedImageFormat,
        Code::MissingFile,
        Code::EmptyFile,
        Code::UnknownPart,
        Code::ImageUndecodable,
        Code::ClipTooLarge,
        Code::ClipUndecodable,
        Code::InvalidOptions,
        Code::InvalidInit,
        Code::InvalidWebhookUrl,
        Code::WebhookHostNotAllowed,
        Code::WebhooksDisabled,
        Code::LimitExceeded,
        Code::IdempotencyKeyReused,
        Code::RateLimited,
        Code::QuotaExceeded,
        Code::Unauthorized,
        Code::QueueFull,
        Code::ShuttingDown,
        Code::NotReady,
        Code::TooManyConnections,
        Code::InsufficientStorage,
        Code::DatabaseUnavailable,
        Code::Internal,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Code::BadRequest => "bad_request",
            Code::MalformedMultipart => "malformed_multipart",
            Code::OptionsNotJson => "options_not_json",
            Code::InvalidQuery => "invalid_query",
            Code::InvalidIdempotencyKey => "invalid_idempotency_key",
            Code::NotFound => "not_found",
            Code::JobNotFound => "job_not_found",
            Code::ResultNotStored => "result_not_stored",
            Code::MethodNotAllowed => "method_not_allowed",
            Code::NotAcceptable => "not_acceptable",
            Code::JobNotSucceeded => "job_not_succeeded",
            Code::JobAlreadyFinished => "job_already_finished",
            Code::PayloadTooLarge => "payload_too_large",
            Code::HeadersTooLarge => "headers_too_large",
            Code::BodyTimeout => "body_timeout",
            Code::ImageTooLarge => "image_too_large",
            Code::UnsupportedMediaType => "unsupported_media_type",
            Code::UnsupportedImageFormat => "unsupported_image_format",
            Code::MissingFile => "missing_file",
            Code::EmptyFile => "empty_file",
            Code::UnknownPart => "unknown_part",
            Code::ImageUndecodable => "image_undecodable",
            Code::ClipTooLarge => "clip_too_large",
            Code::ClipUndecodable => "clip_undecodable",
            Code::InvalidOptions => "invalid_options",
            Code::InvalidInit => "invalid_init",
            Code::InvalidWebhookUrl => "invalid_webhook_url",
            Code::WebhookHostNotAllowed => "webhook_host_not_allowed",
            Code::WebhooksDisabled => "webhooks_disabled",
            Code::LimitExceeded => "limit_exceeded",
            Code::IdempotencyKeyReused => "idempotency_key_reused",
            Code::RateLimited => "rate_limited",
            Code::QuotaExceeded => "quota_exceeded",
            Code::Unauthorized => "unauthorized",
            Code::QueueFull => "queue_full",
            Code::ShuttingDown => "shutting_down",
            Code::NotReady => "not_ready",
            Code::TooManyConnections => "too_many_connections",
            Code::InsufficientStorage => "insufficient_storage",
            Code::DatabaseUnavailable => "database_unavailable",
            Code::Internal => "internal_error",
        }
    }

    pub fn status(self) -> StatusCode {
        use Code::*;
        match self {
            BadRequest
            | MalformedMultipart
            | OptionsNotJson
            | InvalidQuery
            | InvalidIdempotencyKey => StatusCode::BAD_REQUEST,
            NotFound | JobNotFound | ResultNotStored => StatusCode::NOT_FOUND,
            MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            NotAcceptable => StatusCode::NOT_ACCEPTABLE,
            JobNotSucceeded | JobAlreadyFinished => StatusCode::CONFLICT,
            PayloadTooLarge | ImageTooLarge | ClipTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            HeadersTooLarge => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            BodyTimeout => StatusCode::REQUEST_TIMEOUT,
            UnsupportedMediaType | UnsupportedImageFormat => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            MissingFile
            | EmptyFile
            | UnknownPart
            | ImageUndecodable
            | ClipUndecodable
            | InvalidOptions
            | InvalidInit
            | InvalidWebhookUrl
            | WebhookHostNotAllowed
            | WebhooksDisabled
            | LimitExceeded
            | IdempotencyKeyReused => StatusCode::UNPROCESSABLE_ENTITY,
            RateLimited | QuotaExceeded => StatusCode::TOO_MANY_REQUESTS,
            Unauthorized => StatusCode::UNAUTHORIZED,
            QueueFull | ShuttingDown | NotReady | TooManyConnections | DatabaseUnavailable => {
                StatusCode::SERVICE_UNAVAILABLE
            }
            InsufficientStorage => StatusCode::INSUFFICIENT_STORAGE,
            Internal => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    pub fn title(self) -> &'static str {
        use Code::*;
        match self {
            BadRequest => "Bad request",
            MalformedMultipart => "The multipart body cannot be parsed",
            OptionsNotJson => "The options part is not JSON",
            InvalidQuery => "Invalid query parameters",
            InvalidIdempotencyKey => "Invalid Idempotency-Key header",
            NotFound => "No such resource",
            JobNotFound => "No such job",
            ResultNotStored => "This result format was not stored for the job",
            MethodNotAllowed => "Method not allowed on this resource",
            NotAcceptable => "No result in an acceptable format",
            JobNotSucceeded => "The job has no result",
            JobAlreadyFinished => "The job has already finished",
            PayloadTooLarge => "Request body too large",
            HeadersTooLarge => "Request headers too large",
            BodyTimeout => "The request body stopped arriving",
            ImageTooLarge => "Image too large",
            UnsupportedMediaType => "Unsupported request content type",
            UnsupportedImageFormat => "Unsupported image format",
            MissingFile => "The file part is missing",
            EmptyFile => "The uploaded file is empty",
            UnknownPart => "Unknown multipart part",
            ImageUndecodable => "The image cannot be decoded",
            ClipTooLarge => "The clip is over a limit",
            ClipUndecodable => "The clip cannot be decoded",
            InvalidOptions => "Invalid job options",
            InvalidInit => "Invalid initial drawing",
            InvalidWebhookUrl => "Invalid webhook URL",
            WebhookHostNotAllowed => "The webhook host is not on the allow-list",
            WebhooksDisabled => "This server sends no webhooks",
            LimitExceeded => "Job options exceed a configured limit",
            IdempotencyKeyReused => "Idempotency-Key reused with a different request",
            RateLimited => "Too many submissions",
            QuotaExceeded => "Too many active jobs for this API key",
            Unauthorized => "Missing or unknown API key",
            QueueFull => "The job queue is full",
            ShuttingDown => "The service is shutting down",
            NotReady => "The service is not ready",
            TooManyConnections => "Too many open connections",
            InsufficientStorage => "The server has no room to store the upload",
            DatabaseUnavailable => "The database cannot be reached",
            Internal => "Internal error",
        }
    }
}

/// One problem response.
#[derive(Clone, Debug)]
pub struct Problem {
    pub code: Code,
    pub detail: String,
    /// Seconds, sent as `Retry-After` (429 and 503).
    pub retry_after: Option<u64>,
}

#[derive(Serialize)]
struct Body<'a> {
    #[serde(rename = "type")]
    kind: String,
    title: &'static str,
    status: u16,
    detail: &'a str,
    code: &'static str,
}

impl Problem {
    pub fn new(code: Code, detail: impl Into<String>) -> Self {
        Problem {
            code,
            detail: detail.into(),
            retry_after: None,
        }
    }

    pub fn retry_after(mut self, seconds: u64) -> Self {
        self.retry_after = Some(seconds.max(1));
        self
    }

    /// A 500 whose cause is logged, not shown.
    pub fn internal(context: &str, cause: impl std::fmt::Display) -> Self {
        tracing::error!(%cause, "{context}");
        Problem::new(
            Code::Internal,
            "an internal error occurred; it has been logged",
        )
    }

    pub fn job_not_found(id: &str) -> Self {
        Problem::new(Code::JobNotFound, format!("no job with id {id:?}"))
    }

    /// The JSON body.
    pub fn body(&self) -> String {
        let b = Body {
            kind: format!("urn:linesplat:problem:{}", self.code.as_str()),
            title: self.code.title(),
            status: self.code.status().as_u16(),
            detail: &self.detail,
            code: self.code.as_str(),
        };
        serde_json::to_string(&b).unwrap_or_else(|_| "{}".into())
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let mut r = (
            self.code.status(),
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/problem+json"),
            )],
            self.body(),
        )
            .into_response();
        if let Some(s) = self.retry_after {
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if self.code == Code::Unauthorized {
            r.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"linesplat\""),
            );
        }
        r
    }
}

/// Seconds a client is told to wait when the database cannot be reached.
pub const DATABASE_RETRY_AFTER: u64 = 5;

impl From<sqlx::Error> for Problem {
    /// A database that cannot be reached is a 503 worth retrying; any other database error is
    /// an internal one.
    fn from(e: sqlx::Error) -> Self {
        if crate::service::store::is_unavailable(&e) {
            tracing::warn!(error = %e, "database unavailable");
            return Problem::new(
                Code::DatabaseUnavailable,
                "the database cannot be reached; nothing was changed, try again",
            )
            .retry_after(DATABASE_RETRY_AFTER);
        }
        Problem::internal("database error", e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_unique_and_errors_are_never_2xx() {
        let mut seen = std::collections::HashSet::new();
        for c in Code::ALL {
            assert!(seen.insert(c.as_str()), "{} twice", c.as_str());
            assert!(c.status().as_u16() >= 400, "{}", c.as_str());
        }
    }

    #[test]
    fn an_unreachable_database_is_a_503_to_retry_and_a_bad_query_a_500() {
        let p = Problem::from(sqlx::Error::PoolTimedOut);
        assert_eq!(p.code, Code::DatabaseUnavailable);
        assert_eq!(p.code.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(p.retry_after, Some(DATABASE_RETRY_AFTER));
        let refused = std::io::Error::from(std::io::ErrorKind::ConnectionRefused);
        assert_eq!(
            Problem::from(sqlx::Error::Io(refused)).code,
            Code::DatabaseUnavailable
        );
        let p = Problem::from(sqlx::Error::RowNotFound);
        assert_eq!(p.code, Code::Internal);
        assert_eq!(p.retry_after, None);
    }

    #[test]
    fn body_and_headers() {
        let r = Problem::new(Code::QueueFull, "1000 jobs queued")
            .retry_after(7)
            .into_response();
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(r.headers()[header::RETRY_AFTER], "7");
        assert_eq!(
            r.headers()[header::CONTENT_TYPE],
            "application/problem+json"
        );
        let v: serde_json::Value =
            serde_json::from_str(&Problem::new(Code::JobNotFound, "x").body()).unwrap();
        assert_eq!(v["code"], "job_not_found");
        assert_eq!(v["status"], 404);
        assert_eq!(v["type"], "urn:linesplat:problem:job_not_found");
    }
}
