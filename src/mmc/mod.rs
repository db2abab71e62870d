//! Mirror Motion Compensation: the predictor / command / lag / truth pipeline of the EOS study.

pub mod command;
pub mod lag;
pub mod pipeline;
pub mod reproduce;
