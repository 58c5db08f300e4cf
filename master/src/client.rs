//! A client of a master's Control service: connecting (address, TLS, token through `proto::transport`) and the calls the command line and the report make.

use proto::transport::{Bearer, MAX_CLIENT_MESSAGE_BYTES, Target, TransportError};
use proto::v1;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// A Control client that adds the bearer token, when there is one, to every call.
pub type ControlClient = v1::control_client::ControlClient<InterceptedService<Channel, Bearer>>;

/// Why a call to the master failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The master could not be reached (or the address, CA or token is wrong).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The master answered with an error status.
    #[error("{code:?}: {message}")]
    Status {
        /// The gRPC status code.
        code: tonic::Code,
        /// The master's message.
        message: String,
    },
    /// The master's answer does not make sense.
    #[error("the master sent {0}")]
    Wire(String),
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> ClientError {
        ClientError::Status {
            code: s.code(),
            message: s.message().to_string(),
        }
    }
}

/// Connects a Control client.
pub async fn connect(target: &Target) -> Result<ControlClient, ClientError> {
    let channel = target.channel().await?;
    Ok(
        v1::control_client::ControlClient::with_interceptor(channel, target.bearer())
            .max_decoding_message_size(MAX_CLIENT_MESSAGE_BYTES),
    )
}

/// Creates an experiment from its TOML text.
pub async fn create_experiment(
    client: &mut ControlClient,
    toml: String,
) -> Result<v1::CreateExperimentResponse, ClientError> {
    let request = v1::CreateExperimentRequest {
        toml,
        dry_run: false,
    };
    Ok(client.create_experiment(request).await?.into_inner())
}

/// One run's status (GetRun).
pub async fn run_status(
    client: &mut ControlClient,
    run_id: u64,
) -> Result<v1::RunStatus, ClientError> {
    Ok(client
        .get_run(v1::GetRunRequest { run_id })
        .await?
        .into_inner())
}

/// The stream of a run's generations from `from_generation` (WatchRun):
/// the stored ones first, then each new one until the run ends.
pub async fn watch_run(
    client: &mut ControlClient,
    run_id: u64,
    from_generation: u32,
) -> Result<tonic::Streaming<v1::GenerationSummary>, ClientError> {
    let request = v1::WatchRunRequest {
        run_id,
        from_generation,
    };
    Ok(client.watch_run(request).await?.into_inner())
}

/// Whether the master's gRPC health service says it is serving.
pub async fn is_serving(target: &Target) -> Result<bool, ClientError> {
    use tonic_health::pb::health_check_response::ServingStatus;
    let mut health = tonic_health::pb::health_client::HealthClient::new(target.channel().await?);
    let status = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await?
        .into_inner()
        .status;
    Ok(status == ServingStatus::Serving as i32)
}
