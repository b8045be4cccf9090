//! The graph-building context of one copy of the pair network: the graph, whether to dump
//! intermediates, and the scopes its inputs and its nodes and outputs are named in. Every
//! port a builder declares goes through here (see [`crate::ports`]).

use huprior3r_engine::graph::{Graph, TensorId};

use crate::error::Result;
use crate::ports::{Dump, Port, PortName, Scope};

/// One copy of the pair network being built into a graph.
pub(crate) struct Stage<'a> {
    /// The graph being built.
    pub g: &'a mut Graph,
    /// Whether to output the intermediates ([`Dump`]).
    pub dump: bool,
    /// The scope of the inputs (images, network priors, point guides).
    pub inputs: Scope,
    /// The scope of the nodes and outputs.
    pub nodes: Scope,
}

impl Stage<'_> {
    /// The prefix of view `v`'s node names (`view1.`, `b2.view2.`, `refine.view1.`).
    pub fn at(&self, v: usize) -> String {
        self.nodes.view(v)
    }

    /// The name of view `v`'s input `port`.
    pub fn input_name(&self, v: usize, port: Port) -> String {
        PortName::new(self.inputs, v, port).name()
    }

    /// Declares view `v`'s input `port` of `shape`.
    pub fn input(&mut self, v: usize, port: Port, shape: &[usize]) -> Result<TensorId> {
        let name = self.input_name(v, port);
        Ok(self.g.input(&name, shape)?)
    }

    /// Marks `t` as view `v`'s output `port`.
    pub fn output(&mut self, v: usize, port: Port, t: TensorId) -> Result<()> {
        Ok(self.g.output(&PortName::new(self.nodes, v, port).name(), t)?)
    }

    /// With `dump`, outputs `t` as view `v`'s intermediate `d`.
    pub fn dump(&mut self, v: usize, d: Dump, t: TensorId) -> Result<()> {
        if self.dump {
            self.output(v, Port::Dump(d), t)?;
        }
        Ok(())
    }
}
