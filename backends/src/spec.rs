//! `--backend KIND`: parsing the kind and opening the backend it names.

use std::path::PathBuf;
use std::sync::Arc;

use crate::backend::{Backend, Error};
use crate::http::{Api, HttpBackend, HttpSettings, Pricing, RetrySettings, Secret};
use crate::plugin::Plugin;
use crate::replay::{Recorder, Replay};

/// A backend kind as `--backend` names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Spec {
    /// `builtin`: the template planner, no LLM.
    Builtin,
    /// `anthropic`: the Messages API.
    Anthropic,
    /// `openai`: chat completions (hosted, or a local server through `--base-url`).
    OpenAi,
    /// `replay:FILE`.
    Replay(PathBuf),
    /// `record:FILE`, wrapping `--record-backend`.
    Record(PathBuf),
    /// `plugin:LIB`.
    Plugin(PathBuf),
}

const KINDS: &str = "builtin, anthropic, openai, replay:FILE, record:FILE, plugin:LIB";

impl Spec {
    /// Parses `builtin`, `anthropic`, `openai`, `replay:FILE`, `record:FILE`, `plugin:LIB`.
    pub fn parse(s: &str) -> Result<Spec, Error> {
        let path = |p: &str, kind: &str| {
            if p.is_empty() {
                Err(Error::Config(format!(
                    "--backend {s}: {kind}: needs a file"
                )))
            } else {
                Ok(PathBuf::from(p))
            }
        };
        match s.split_once(':') {
            None if s == "builtin" => Ok(Spec::Builtin),
            None if s == "anthropic" => Ok(Spec::Anthropic),
            None if s == "openai" => Ok(Spec::OpenAi),
            Some(("replay", p)) => path(p, "replay").map(Spec::Replay),
            Some(("record", p)) => path(p, "record").map(Spec::Record),
            Some(("plugin", p)) => path(p, "plugin").map(Spec::Plugin),
            _ => Err(Error::Config(format!(
                "--backend {s}: unknown kind (expected one of {KINDS})"
            ))),
        }
    }
}

/// Everything besides the kind that opening a backend reads.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// `--base-url`.
    pub base_url: Option<String>,
    /// `--model`.
    pub model: Option<String>,
    /// `--embed-model` (OpenAI format).
    pub embed_model: Option<String>,
    /// `--record-backend`, the kind `record:FILE` wraps.
    pub record_backend: Option<String>,
    /// Retries and timeouts.
    pub retry: RetrySettings,
    /// Price override.
    pub pricing: Option<Pricing>,
    /// ANTHROPIC_API_KEY.
    pub anthropic_key: Option<Secret>,
    /// OPENAI_API_KEY.
    pub openai_key: Option<Secret>,
    /// The scenes the builtin planner looks tasks up in (`--scenes DIR` included); `None`:
    /// the benchmark scenes.
    pub library: Option<scenes::SceneLibrary>,
    /// How to start plugin hosts (the binary's hidden subcommand); `None`: plugins load in
    /// this process, where a crash in one ends the run.
    pub plugin_host: Option<crate::plugin::Host>,
}

impl Options {
    /// Options with the keys read from the environment (the only place keys come from).
    pub fn with_env_keys(mut self) -> Self {
        self.anthropic_key = Secret::from_env(Api::Anthropic.key_var());
        self.openai_key = Secret::from_env(Api::OpenAi.key_var());
        self
    }
}

/// The default model of each hosted API.
fn default_model(api: Api) -> &'static str {
    match api {
        Api::Anthropic => "claude-sonnet-4-5",
        Api::OpenAi => "gpt-4.1-mini",
    }
}

/// Opens the backend `spec` names.
pub fn open(spec: &Spec, o: &Options) -> Result<Arc<dyn Backend>, Error> {
    let http = |api: Api, key: &Option<Secret>| -> Result<Arc<dyn Backend>, Error> {
        let embed_model = match api {
            // Hosted OpenAI has embeddings; a local server only when one is named.
            Api::OpenAi if o.base_url.is_none() => o
                .embed_model
                .clone()
                .or_else(|| Some("text-embedding-3-small".into())),
            _ => o.embed_model.clone(),
        };
        Ok(Arc::new(HttpBackend::new(HttpSettings {
            api,
            base_url: o.base_url.clone(),
            model: o.model.clone().unwrap_or_else(|| default_model(api).into()),
            embed_model,
            key: key.clone(),
            retry: o.retry.clone(),
            pricing: o.pricing,
        })?))
    };
    match spec {
        Spec::Builtin => {
            let library = match &o.library {
                Some(l) => l.clone(),
                None => scenes::SceneLibrary::builtin()
                    .map_err(|e| Error::Config(format!("builtin: the scene library: {e}")))?,
            };
            Ok(Arc::new(crate::builtin::Builtin::new(library)))
        }
        Spec::Anthropic => http(Api::Anthropic, &o.anthropic_key),
        Spec::OpenAi => http(Api::OpenAi, &o.openai_key),
        Spec::Replay(f) => Ok(Arc::new(Replay::open(f, o.model.as_deref())?)),
        Spec::Plugin(f) => Ok(Arc::new(Plugin::open(f, o.plugin_host.as_ref())?)),
        Spec::Record(f) => {
            let inner = o.record_backend.as_deref().ok_or_else(|| {
                Error::Config(format!(
                    "--backend record:{}: needs --record-backend KIND",
                    f.display()
                ))
            })?;
            let inner_spec = Spec::parse(inner)?;
            if matches!(inner_spec, Spec::Record(_)) {
                return Err(Error::Config(format!(
                    "--record-backend {inner}: a recording cannot wrap another recording"
                )));
            }
            Ok(Arc::new(Recorder::open(open(&inner_spec, o)?, f)?))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse_and_bad_ones_are_named() {
        assert_eq!(Spec::parse("anthropic").unwrap(), Spec::Anthropic);
        assert_eq!(Spec::parse("builtin").unwrap(), Spec::Builtin);
        assert_eq!(
            Spec::parse("replay:a/b.jsonl").unwrap(),
            Spec::Replay("a/b.jsonl".into())
        );
        assert_eq!(
            Spec::parse("plugin:/x/lib.so").unwrap(),
            Spec::Plugin("/x/lib.so".into())
        );
        let e = Spec::parse("gemini").unwrap_err().to_string();
        assert!(
            e.contains("--backend gemini") && e.contains("replay:FILE"),
            "{e}"
        );
        let e = Spec::parse("replay:").unwrap_err().to_string();
        assert!(e.contains("needs a file"), "{e}");
    }

    #[test]
    fn hosted_apis_need_a_key_and_local_servers_do_not() {
        let o = Options::default();
        let e = open(&Spec::Anthropic, &o).err().unwrap();
        assert!(
            e.is_bad_input() && e.to_string().contains("ANTHROPIC_API_KEY"),
            "{e}"
        );
        let local = Options {
            base_url: Some("http://127.0.0.1:9/v1".into()),
            ..Options::default()
        };
        assert!(open(&Spec::OpenAi, &local).is_ok());
        let Ok(b) = open(&Spec::Builtin, &o) else {
            panic!("builtin opens with no key or network")
        };
        assert_eq!(b.model(), crate::builtin::MODEL);
        let e = open(&Spec::Record("x.jsonl".into()), &o)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("--record-backend"), "{e}");
    }
}
