//! Where units run (DESIGN §11): a protocol run or a sweep as units of [`work::Work`], the
//! local backend ([`work::run_local`]), the Slurm backend ([`slurm`]) and `csa status`
//! ([`status`]). The top floor below the documents: it names protocols and sweeps, and
//! nothing below it names it.

pub mod slurm;
pub mod status;
pub mod work;
