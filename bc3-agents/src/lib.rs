//! bc3-agents: learning on top of bc3-core. It depends on bc3-core only, never on concrete
//! environments, so an agent trains on anything that implements [`bc3_core::Env`].
