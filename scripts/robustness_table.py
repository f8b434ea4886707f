"""Robustness table from ctrail eval's eval.csv: SR_cl and crash rate per
environment, method and shield, normal vs aggressive traffic, mean over
seeds ± 95 % Student-t half-width, and the drop (normal - aggressive)
paired by seed."""
import csv, sys, statistics as st
from collections import defaultdict
T975 = {1:12.706,2:4.303,3:3.182,4:2.776,5:2.571,6:2.447,7:2.365,8:2.306,9:2.262,10:2.228,11:2.201,12:2.179,13:2.160,14:2.145,15:2.131,19:2.093,29:2.045}
def ci(xs):
    n=len(xs); m=st.mean(xs)
    if n<2: return m,0.0
    return m, T975.get(n-1,2.0)*st.stdev(xs)/n**0.5
rows=list(csv.DictReader(open(sys.argv[1])))
d=defaultdict(dict)
for r in rows:
    key=(r['environment'],r['method'],r['shield'] or '-')
    a='aggr' if r['aggressive'] else 'normal'
    d[key].setdefault(a,{})[int(r['seed'])]=(float(r['success_rate']),float(r['crash_rate']),int(r['episodes']),r.get('at_fault_crashes',''),r.get('vetoes',''),float(r['sr']))
names={'constant-velocity':'Const. velocity','ucb1':'UCB1 MCTS','ctrail':'C-TRAIL','paper':'C-TRAIL (paper)','without-trust':'w/o Trust','without-dirichlet':'w/o Dirichlet','without-adaptive-update':'w/o Adaptive update'}
order=list(names)
def f(m,h): return f"{100*m:.1f} ± {100*h:.1f}"
OPEN = len(sys.argv) > 2
if OPEN:
    print("| environment | method | shield | SR normal (%) | SR 30 % aggr. (%) | SR drop (points) |")
    print("|---|---|---|---|---|---|")
else:
    print("| environment | method | shield | SR_cl normal (%) | SR_cl 30 % aggr. (%) | SR_cl drop (points) | crash normal (%) | crash 30 % aggr. (%) | crash rise (points) | at-fault crashes, normal / aggr. |")
    print("|---|---|---|---|---|---|---|---|---|---|")
for key in sorted(d, key=lambda k:(k[0], order.index(k[1]) if k[1] in order else 99, k[2]!='on')):
    env,meth,sh=key
    n=d[key].get('normal',{}); a=d[key].get('aggr',{})
    seeds=sorted(set(n)&set(a))
    sr_n=[n[s][0] for s in seeds]; sr_a=[a[s][0] for s in seeds]
    cr_n=[n[s][1] for s in seeds]; cr_a=[a[s][1] for s in seeds]
    drop=[x-y for x,y in zip(sr_n,sr_a)]; rise=[y-x for x,y in zip(cr_n,cr_a)]
    eps=sum(n[s][2] for s in seeds)
    def tot(dd,i):
        v=[dd[s][i] for s in seeds]
        return str(sum(int(x) for x in v)) if all(x!='' for x in v) else '–'
    if OPEN:
        o_n=[n[s][5] for s in seeds]; o_a=[a[s][5] for s in seeds]
        print(f"| {env} | {names.get(meth,meth)} | {sh} | {f(*ci(o_n))} | {f(*ci(o_a))} | {f(*ci([x-y for x,y in zip(o_n,o_a)]))} |")
    else:
        print(f"| {env} | {names.get(meth,meth)} | {sh} | {f(*ci(sr_n))} | {f(*ci(sr_a))} | {f(*ci(drop))} | {f(*ci(cr_n))} | {f(*ci(cr_a))} | {f(*ci(rise))} | {tot(n,3)} / {tot(a,3)} |")
